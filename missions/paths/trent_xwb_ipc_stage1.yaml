# The paper's navigation path to the first stage of the IPC of a Rolls-Royce Trent XWB
# (Axinte et al., section VI.B, Figure 14). Base frame: origin at the guide exit, +x along the
# exit, +z up. Each arc turns the current heading toward a world direction, in the plane the
# two span. Total 1161 mm.
name: trent_xwb_ipc_stage1
description: guide exit to IPC stage 1 (paper VI.B)
segments:
  - arc: {angle_deg: 19, length_mm: 132, toward: [0, 0, 1]}    # 19 deg bend toward +z
  - line: {length_mm: 280}                                     # straight, tilted 19 deg
  - arc: {angle_deg: 25, length_mm: 349, toward: [0, -1, 0]}   # 25 deg bend toward -y
  - line: {length_mm: 300}                                     # straight
  - arc: {angle_deg: 25, length_mm: 100, toward: [0, 1, 0]}    # 25 deg bend toward +y
