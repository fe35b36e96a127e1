# Inspect the notched IPC stage-1 blade, blend the notch out on the wing, verify, retract.
#
# The README's demo: `onwing run missions/ipc_stage1_inspect_and_blend.yaml --headless`.
# Plan the way in through the engine model (plan_path, target "for=blend": a stand-off from
# which the last three sections can machine the blend there; the paper's hand-made path is the
# fallback when no path is found), uncoil 20 mm (S-bend correction of the coil's exit error),
# follow the path to the stand-off in front of blade ipc_r1/00 (on arrival the tip cameras register the
# blade and the tip stage moves the tool to where the path put it, relative to the blade: the arm as
# built ends its path millimetres from where the model puts it), measure the leading-edge notch, plan the
# circular stress-relief blend (length-to-depth ratio 4, 0.1 mm cleanup) and check it
# against the blend limits below, machine it with the last three sections while the rest of
# the arm holds, re-image and measure the blended edge against the plan, retract.
#
# Blend limits are engine-manual figures that are not public: the values here are
# placeholders for the mock-up (an operator puts the manual's figures for the blade here).
# A plan outside them is refused and the engine comes off the wing instead. If any step
# fails, the fallback retracts along the recorded insertion and the mission fails with the
# first failure's reason.
#
# verify_blend's tolerance is the simulation goal, 0.02 mm (the paper achieved 0.2 mm on its arc;
# an operator sets the engine manual's figure here). Measured: the cut lands within 0.001 mm of
# the plan on the in-process simulator (tests/test_blend_accuracy.py), and verify_blend measures
# it within 0.003-0.007 mm on the simulated pack. The stereo pair cannot see the last ~0.07 mm
# at each end of the blend from one stand-off; verify compares the rows where its measurement
# responds to depth and reports the share compared (blend_check.resolved_fraction).
mission: ipc_stage1_inspect_and_blend
description: uncoil, navigate to IPC stage 1, inspect, blend the notch, verify, retract
robot: robots/slender_25dof.yaml
world: worlds/trent_ipc_mockup.yaml
pack: embedded
# 25 Hz: the drum feeds 2 mm/s, so a tick moves the arm 0.08 mm; measured on the simulated
# pack, 25 and 50 Hz give the same navigation, measurement and blend figures, and 25 Hz costs
# the executive 35 % less CPU over the mission's ~1270 s of mission time.
tick_hz: 25
blackboard:
  blend_verified: false
  use_planned: false
  planned_path: null
tree:
  selector:
    name: mission
    children:
      - sequence:
          name: repair
          children:
            # Before anything moves: plan a path to the notch that ends with the tip stage bent
            # (a straight tip stage cannot move the cutter along its own axis, so from a plain
            # camera stand-off the blend could not follow its cutter path: 0.72 mm off, measured).
            # The tip-following check is left to tip_follow itself (it runs the same solver and
            # stops on drift or clearance), so planning adds only the search, a few seconds.
            # Exactly one navigation branch runs (the check picks it): a failure while following
            # the planned path goes to the mission's fallback (retract), never to a second insertion.
            - selector:
                name: choose_path
                children:
                  - sequence:
                      name: planned
                      children:
                        - plan_path: {target: "blade=ipc_r1/00 look=notch for=blend", clearance_mm: 2.0, check_follow: false}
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
                        - tip_follow: {path_key: planned_path, drift_limit_mm: 10.0, clearance_mm: 0.5, register_blade: ipc_r1/00}
                  - sequence:
                      name: along_hand_made_path
                      children:
                        - check: {expression: "use_planned == False"}
                        - tip_follow: {path_file: paths/trent_xwb_ipc_stage1.yaml, drift_limit_mm: 10.0, clearance_mm: 0.5, register_blade: ipc_r1/00}
            - hold: {duration_s: 1.0}
            - inspect: {blade: ipc_r1/00, max_uncertainty_mm: 0.05}
            - blend:
                ratio: 4.0
                cleanup_margin_mm: 0.1
                depth_per_pass_mm: 0.15
                limit_depth_mm: 1.5        # placeholder: the engine manual's figure goes here
                limit_length_mm: 10.0      # placeholder
                limit_span_min: 0.1
                limit_span_max: 0.9
                rpm: 8000
            - verify_blend: {max_error_mm: 0.02}   # the goal in simulation; see the note above
            - retract: {}
      - sequence:
          name: fallback
          children:
            - retract: {}
            - check: {name: repaired, expression: "blend_verified == True"}
