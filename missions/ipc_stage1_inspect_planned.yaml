# Inspect the notched IPC stage-1 blade along a path planned through the engine model.
#
# Before anything moves, plan_path searches the mock-up for a path from the guide exit to a
# camera stand-off in front of the notch on blade ipc_r1/00 (each section within its bend
# limit, the whole tapered body 2 mm clear during the insertion). If it finds one, the arm
# follows it; if not, the hand-made path (the paper's Trent route) is followed instead. Exactly
# one of the two navigation branches runs (the check picks it), so a failure while following
# the planned path goes to the mission's fallback (retract), never to a second insertion.
mission: ipc_stage1_inspect_planned
description: plan a path to the notch, uncoil, navigate (planned, or the hand-made path), inspect, retract
robot: robots/slender_25dof.yaml
world: worlds/trent_ipc_mockup.yaml
pack: embedded
# 25 Hz, as the other Trent missions: the drum feeds 2 mm/s, so a tick moves the arm 0.08 mm; 25 and
# 50 Hz give the same navigation and measurement figures, at half the executive's ticks.
tick_hz: 25
blackboard:
  defect_found: false
  use_planned: false
  planned_path: null
tree:
  selector:
    name: mission
    children:
      - sequence:
          name: inspect_blade
          children:
            - selector:
                name: choose_path
                children:
                  - sequence:
                      name: planned
                      children:
                        - plan_path: {target: "blade=ipc_r1/00 look=notch", clearance_mm: 2.0, check_follow: false}
                        - set: {values: {use_planned: true}}
                  - set: {values: {use_planned: false}}
            - uncoil: {feed_mm: 20.0}
            - selector:
                name: navigate
                children:
                  - sequence:
                      name: along_planned_path
                      children:
                        - check: {expression: "use_planned == True"}
                        - tip_follow: {path_key: planned_path, drift_limit_mm: 10.0, clearance_mm: 0.5}
                  - sequence:
                      name: along_hand_made_path
                      children:
                        - check: {expression: "use_planned == False"}
                        - tip_follow: {path_file: paths/trent_xwb_ipc_stage1.yaml, drift_limit_mm: 10.0, clearance_mm: 0.5}
            - hold: {duration_s: 1.0}
            - inspect: {blade: ipc_r1/00, max_uncertainty_mm: 0.05}
            - retract: {}
      - sequence:
          name: fallback
          children:
            - retract: {}
            - check: {name: inspected, expression: "defect_found == True"}
