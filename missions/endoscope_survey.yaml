# Endoscope survey: the operator steers the tip from another machine while the arm advances.
#
# Uncoil 20 mm, then advance 60 mm in straight pieces of 10 mm along a heading the operator
# turns with `onwing remote --id r1 nudge --yaw-deg 5 --pitch-deg -2` (each nudge takes effect
# at the next piece; the body follows the tip's path), hold, and retract along the recorded
# insertion. No world model: the survey is in free space in front of the guide.
mission: endoscope_survey
description: remote-steered endoscope advance, then retract
robot: robots/slender_25dof.yaml
pack: embedded
tick_hz: 50
tree:
  selector:
    name: mission
    children:
      - sequence:
          name: survey
          children:
            - uncoil: {feed_mm: 20.0}
            - endoscope: {length_mm: 60.0, advance_mm: 10.0, max_nudge_deg: 15.0}
            - hold: {duration_s: 1.0}
            - retract: {}
      - sequence:
          name: fallback
          children:
            - retract: {}
            - check: {name: surveyed, expression: "False"}
