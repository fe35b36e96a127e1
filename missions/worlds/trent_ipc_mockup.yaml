# A parametric mock-up of a Trent-class core gas path, from the core inlet behind the fan to
# the first two stages of the intermediate-pressure compressor (IPC): what the arm of
# Axinte et al. navigates in their Fig. 14 (path: missions/paths/trent_xwb_ipc_stage1.yaml).
#
# Engine frame: X along the engine axis, downstream; Z up (top dead centre); Y = Z x X;
# origin on the axis at the mock-up's datum plane (here: the core-inlet splitter lip).
# Angles of aerofoils (phase_deg) are rotations about +X from top dead centre.
# Units: mm, degrees at this operator-facing edge.
#
# ESTIMATES. No public drawing gives these figures. Counts, radii, chords and gaps are
# order-of-magnitude estimates for a Trent-class IPC (IPC stage 1 about 36 blades and 52
# vanes, casing radius about 0.50 m, hub about 0.37 m, axial chords 40-50 mm, row gaps
# 12-20 mm, stator pitch at mid-radius about 52 mm with a 25-35 mm throat). The duct upstream
# of the IGVs is shaped to hold the paper's navigation path, not taken from a drawing.
name: trent_ipc_mockup
description: Trent-class core inlet to IPC stage 2 (estimates), notched IPC stage-1 blade 00, defects on blades 09, 15, 22
estimates: true

annulus:
  stations:                   # ESTIMATE: core-inlet duct, then the IPC annulus
    - {x_mm: -150.0, inner_radius_mm: 440.0, outer_radius_mm: 580.0}
    - {x_mm: 300.0,  inner_radius_mm: 430.0, outer_radius_mm: 560.0}
    - {x_mm: 700.0,  inner_radius_mm: 400.0, outer_radius_mm: 530.0}
    - {x_mm: 1000.0, inner_radius_mm: 375.0, outer_radius_mm: 505.0}
    - {x_mm: 1040.0, inner_radius_mm: 370.0, outer_radius_mm: 500.0}
    - {x_mm: 1150.0, inner_radius_mm: 374.0, outer_radius_mm: 498.0}
    - {x_mm: 1280.0, inner_radius_mm: 385.0, outer_radius_mm: 495.0}

rows:                         # upstream first; axial_position_mm is the leading-edge plane
  - name: igv                 # ESTIMATE: inlet guide vanes, low stagger (open position)
    kind: vane
    count: 52
    axial_position_mm: 1042.0
    phase_deg: 3.0            # a passage centred on the arm's way in at top dead centre
    chord_mm: 42.0
    stagger_deg: 12.0
    camber: 0.03
    thickness: 0.08
  - name: ipc_r1              # ESTIMATE: IPC stage-1 rotor, 36 blades, axial chord ~44.5 mm
    kind: blade
    count: 36
    axial_position_mm: 1100.0 # 16 mm behind the IGV trailing edge
    phase_deg: 0.0
    chord_mm: 63.0
    stagger_deg: 45.0
    camber: 0.05
    thickness: 0.06           # leading-edge radius ~0.25 mm
    tip_gap_mm: 1.0
  - name: ipc_s1              # ESTIMATE: IPC stage-1 stator, 52 vanes, throat ~34 mm at mid-radius
    kind: vane
    count: 52
    axial_position_mm: 1160.0
    phase_deg: 0.0
    chord_mm: 50.0
    stagger_deg: -45.0
    camber: 0.05
    thickness: 0.07
  - name: ipc_r2              # ESTIMATE: IPC stage-2 rotor
    kind: blade
    count: 40
    axial_position_mm: 1210.0
    phase_deg: 0.0
    chord_mm: 55.0
    stagger_deg: 45.0
    camber: 0.05
    thickness: 0.06
    tip_gap_mm: 1.0

defects:
  - blade: ipc_r1/00          # the blade at top dead centre
    kind: notch               # foreign-object nick in the leading edge
    span_position: 0.6        # 0 hub .. 1 tip
    width_mm: 3.0             # along the edge (the notch's mouth)
    depth_mm: 0.8             # into the chord
    shape: u                  # u (elliptical bottom) or v (straight flanks)
  # for a survey of the stage (one of each kind and size; ipc_r1/22 deeper than the shipped
  # missions' blend limit, 1.5 mm less the 0.1 mm cleanup: a reject)
  - {blade: ipc_r1/09, kind: notch, span_position: 0.35, width_mm: 1.8, depth_mm: 0.45, shape: v}
  - {blade: ipc_r1/15, kind: erosion, span_position: 0.55, width_mm: 6.0, depth_mm: 0.2}
  - {blade: ipc_r1/22, kind: notch, span_position: 0.7, width_mm: 4.0, depth_mm: 1.6, shape: u}

access_port:
  name: core_inlet            # the guide is brought through the fan to the core inlet
  centre_mm: [-51.858, 220.762, 469.386]
  axis: [0.945516, 0.002063, -0.325568]
  diameter_mm: 60.0

guide_exit:                   # the arm's base frame in the engine frame
  # placed so that the paper's path (19 deg toward +z over 132 mm, 280 mm, 25 deg toward -y
  # over 349 mm, 300 mm, 25 deg toward +y over 100 mm) ends with the tip disk 35 mm (the TCP
  # 15 mm) in front of the notch on ipc_r1/00, looking downstream: skills.world.design.place_exit
  position_mm: [-51.858, 220.762, 469.386]
  x_axis: [0.945516, 0.002063, -0.325568]
  z_axis: [0.325567, 0.000710, 0.945519]
