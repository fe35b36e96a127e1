# Survey the whole IPC stage-1 rotor from one parked stand-off with the turning tool.
#
# Uncoil the first 20 mm (S-bend correction of the coil's exit error), follow the paper's
# navigation path (Axinte et al. VI.B) to the stage-1 stand-off in front of the datum blade
# ipc_r1/00, and park there. The turning tool (turning_tool: below; docs/protocol.md §9) then
# brings every one of the 36 blades to the cameras; each leading edge is measured where the
# cameras look (about 60 % of the span, +-5 % from this stand-off), the blades are counted from
# the datum by the tool's angle and checked against what the cameras see, and each blade is
# classified against the limits below. The arm retracts along the recorded insertion. If
# anything fails (a lost or stalled turning tool, a blade missed or counted twice), the
# fallback retracts and the mission fails with the first failure's reason.
#
# The rotor never turns while the arm is inside the stage's clearance envelope (the blades'
# swept volume + 5 mm): the stand-off of the paper's path is clear of it by about 9 mm.
#
# LIMITS ARE PLACEHOLDERS. The engine manual's leading-edge damage limits for the blade are not
# public; the figures under classify are made up for the mock-up (an operator puts the manual's
# figures here). Decisions use the measured figures plus their uncertainty.
#
# Not done yet (issue 22): blending the blend-repairable blades from the survey (turning each to
# the arm) and re-verifying them; missions/ipc_stage1_inspect_and_blend.yaml blends one blade.
mission: ipc_stage1_survey
description: navigate to IPC stage 1, survey all 36 blades with the turning tool, classify, retract
robot: robots/slender_25dof.yaml
world: worlds/trent_ipc_mockup.yaml
pack: embedded
turning_tool: ipc_r1
tick_hz: 25
blackboard:
  survey: null
tree:
  selector:
    name: mission
    children:
      - sequence:
          name: survey_stage
          children:
            - uncoil: {feed_mm: 20.0}
            - tip_follow:
                path_file: paths/trent_xwb_ipc_stage1.yaml
                drift_limit_mm: 10.0
                clearance_mm: 0.5
            - hold: {duration_s: 1.0}
            # capture_timeout_s: the wall time a capture may take (a busy machine: several seconds)
            - survey: {stage: ipc_r1, datum_index: 0, speed_deg_s: 30.0, capture_timeout_s: 20.0}
            - classify:
                serviceable_depth_mm: 0.25   # placeholder: the engine manual's figure goes here
                serviceable_length_mm: 3.0   # placeholder
                blend_depth_mm: 1.5          # placeholder
                blend_length_mm: 10.0        # placeholder
                blend_span_min: 0.1          # placeholder
                blend_span_max: 0.9          # placeholder
            - retract: {}
      - sequence:
          name: fallback
          children:
            - retract: {}
            - check: {name: surveyed, expression: "survey is not None"}
