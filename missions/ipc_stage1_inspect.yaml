# Inspect the notched IPC stage-1 blade of the Trent-class mock-up and come back out.
#
# Uncoil the first 20 mm with the S-bend correction of the coil's exit error, follow the
# paper's navigation path (Axinte et al. VI.B) to the stand-off in front of blade ipc_r1/00,
# measure the leading-edge notch with the tip's stereo pair, retract along the recorded
# insertion. If anything fails on the way in, the fallback retracts and the mission fails
# with the first failure's reason.
mission: ipc_stage1_inspect
description: uncoil, navigate to IPC stage 1, inspect the notched blade, retract
robot: robots/slender_25dof.yaml
world: worlds/trent_ipc_mockup.yaml
pack: embedded
# 25 Hz, as the demo mission: the drum feeds 2 mm/s, so a tick moves the arm 0.08 mm; 25 and
# 50 Hz give the same navigation and measurement figures, at half the executive's ticks.
tick_hz: 25
blackboard:
  defect_found: false
tree:
  selector:
    name: mission
    children:
      - sequence:
          name: inspect_blade
          children:
            - uncoil: {feed_mm: 20.0}
            - tip_follow:
                path_file: paths/trent_xwb_ipc_stage1.yaml
                drift_limit_mm: 10.0
                clearance_mm: 0.5
            - hold: {duration_s: 1.0}
            - inspect: {blade: ipc_r1/00, max_uncertainty_mm: 0.05}
            - retract: {}
      - sequence:
          name: fallback
          children:
            - retract: {}
            - check: {name: inspected, expression: "defect_found == True"}
