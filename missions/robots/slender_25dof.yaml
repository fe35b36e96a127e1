# The slender continuum arm of Axinte et al., "Development of a Slender Continuum Robotic
# System for On-wing Inspection/Repair of Gas Turbine Engines" (shared/seed/).
#
# Units: lengths in mm, masses in g, Young's modulus in MPa (N/mm^2), angles in degrees at
# this operator-facing edge (converted to radians on load), forces in N, speeds in mm/s.
#
# Sections are listed base first (section 1 at the guide exit, section 12 at the tip).
#
# Choices where the paper is silent or contradicts itself (each marked "CHOICE" below):
# - Total length. The paper states 1270 mm (IV.A) and 1256 mm (VI.A), but its stage lengths
#   add up to 1500 mm (tip 150 + middle 3x102 + 3x122 + base 678). We keep the tip and
#   middle stages as stated and shorten the base sections to 448 mm in all (3 x 149.333),
#   so that the arm is the stated 1270 mm.
# - Segment layout. Each section has n = 10 segments; each segment is a twin-pivot joint:
#   gap 1 (joint about the section's first axis), a disk, gap 2 (joint about the second
#   axis, at 90 deg), a disk. So each of the 2n gaps takes beta/n of its axis (paper III.B:
#   90 deg over 10 segments = 9 deg per joint). Disk thickness = (S/n - 2 l_j) / 2.
# - Tip rods are 2.5 mm long (paper); 0.75 mm of each end sits in its disk, leaving a free
#   joint length of 1.0 mm. Middle and base lamellae are 1.5 mm long (paper), all free.
#   (With flat faces, the rim of a 40 mm disk would close a 1.5 mm gap at 4.3 deg per joint,
#   half the 9 deg the +-90 deg limit needs: the real disks' faces must be chamfered. The
#   models ignore disk contact; the cable model stays smooth through it, see skills/models/cables.py.)
# - Cable pitch-circle radii r, their increment per disk dr, cable angles and masses are not
#   given in the paper: estimates from the stated diameters (cables 1.5 mm inside the rim,
#   dr from the <= 0.5 deg taper).
# - Joint material: superelastic NiTi for rods and lamellae alike (the paper names NiTi for
#   the rods only). A 1 mm lamella bent 9 deg over 1.5 mm sees 5 % outer strain, which
#   steel (< 1 %) would not survive. youngs_modulus_mpa (75 GPa, austenite) sets the Euler
#   buckling load (eq. 22); bending_modulus_mpa is the secant modulus on the superelastic
#   plateau at the joint limit, which sets the joints' bending stiffness k (eq. 11, 21):
#   about 1.5 sigma_p / eps = 1.5 x 450 MPa / 5 % = 13.5 GPa for a lamella, rounded to
#   12 GPa; 8 GPa for the solid rods (shape factor 1.7, about 10 % strain). With 75 GPa as
#   the bending modulus, eq. (21) would ask 600-1260 N per cable at 90 deg with 200 g,
#   several times the cable's tension limit; with these, 85-110 N (`onwing robot show`).
# - Compliance scale: the payload sag model (skills/models/statics.py: joints plus position-held
#   cables, K = K_joints + J_L^T K_cable J_L) is 2.6 times too stiff against the paper's
#   Table IV; compliance_scale = 2.612 is the least-squares fit (statics.
#   calibrate_compliance_scale): 5.20 / 10.48 / 15.83 / 21.27 mm at 50..200 g against the
#   paper's 5.4 / 10.3 / 15.7 / 21.1 (within 3.7 %), and 4.7 mm for the 45 g end-effector
#   (paper: 4.8). It lumps what the model leaves out (spool and guide play, disk compliance).
name: slender_25dof
description: Axinte et al. 25-DoF slender continuum arm, 1270 mm, tapered 40 -> 13 mm

stages:
  base:
    joint: {type: lamella, length_mm: 1.5, thickness_mm: 1.0, width_mm: 4.5, youngs_modulus_mpa: 75000, bending_modulus_mpa: 12000}
  middle:
    joint: {type: lamella, length_mm: 1.5, thickness_mm: 1.0, width_mm: 3.0, youngs_modulus_mpa: 75000, bending_modulus_mpa: 12000}
  tip:
    joint: {type: rod, length_mm: 1.0, diameter_mm: 1.25, youngs_modulus_mpa: 75000, bending_modulus_mpa: 8000}

# One entry per section, base first. cable_radius_mm is the pitch-circle radius r of the
# cable holes in the section's tip disk; cable_radius_step_mm is dr per disk toward the
# base (paper eq. 7-8). cable_angle_deg places the section's four cables on the disks at
# cable_angle + 90 (+z), 270 (-z), 0 (+y), 180 (-y) deg; cables of distal sections pass
# through proximal disks at their own angle, so the 48 holes of a base disk must differ:
# 7.5 deg apart. CHOICE: the offsets are centred on 0 (within +-41.25 deg) and smallest at
# the tip, so that each section's "+z" cable is the one beta1 > 0 mostly shortens.
sections:
  - {stage: base,   length_mm: 149.333333, outer_diameter_mm: 40.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: -41.25}
  - {stage: base,   length_mm: 149.333333, outer_diameter_mm: 40.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: 41.25}
  - {stage: base,   length_mm: 149.333334, outer_diameter_mm: 40.0, cable_radius_mm: 17.5, cable_radius_step_mm: 0.0,  mass_g: 120.0, cable_angle_deg: -33.75}
  - {stage: middle, length_mm: 122.0,      outer_diameter_mm: 22.0, cable_radius_mm: 9.5,  cable_radius_step_mm: 0.01, mass_g: 45.0,  cable_angle_deg: 33.75}
  - {stage: middle, length_mm: 122.0,      outer_diameter_mm: 22.0, cable_radius_mm: 9.5,  cable_radius_step_mm: 0.01, mass_g: 45.0,  cable_angle_deg: -26.25}
  - {stage: middle, length_mm: 122.0,      outer_diameter_mm: 22.0, cable_radius_mm: 9.5,  cable_radius_step_mm: 0.01, mass_g: 45.0,  cable_angle_deg: 26.25}
  - {stage: middle, length_mm: 102.0,      outer_diameter_mm: 20.0, cable_radius_mm: 8.5,  cable_radius_step_mm: 0.01, mass_g: 32.0,  cable_angle_deg: -18.75}
  - {stage: middle, length_mm: 102.0,      outer_diameter_mm: 20.0, cable_radius_mm: 8.5,  cable_radius_step_mm: 0.01, mass_g: 32.0,  cable_angle_deg: 18.75}
  - {stage: middle, length_mm: 102.0,      outer_diameter_mm: 20.0, cable_radius_mm: 8.5,  cable_radius_step_mm: 0.01, mass_g: 32.0,  cable_angle_deg: -11.25}
  - {stage: tip,    length_mm: 50.0,       outer_diameter_mm: 13.0, cable_radius_mm: 5.0,  cable_radius_step_mm: 0.005, mass_g: 12.0, cable_angle_deg: 11.25}
  - {stage: tip,    length_mm: 50.0,       outer_diameter_mm: 13.0, cable_radius_mm: 5.0,  cable_radius_step_mm: 0.005, mass_g: 12.0, cable_angle_deg: -3.75}
  - {stage: tip,    length_mm: 50.0,       outer_diameter_mm: 13.0, cable_radius_mm: 5.0,  cable_radius_step_mm: 0.005, mass_g: 12.0, cable_angle_deg: 3.75}

segments_per_section: 10
joint_limit_deg: 90.0          # per section and axis (paper: +-90 deg)

spool:
  radius_mm: 10.0              # CHOICE: not given; 10 mm helical spool
  stroke_mm: 200.0             # +-200 mm (paper IV.B)
  max_speed_mm_s: 40.0         # CHOICE: cable speed at the spool
  max_accel_mm_s2: 400.0       # CHOICE
  encoder_resolution_mm: 0.001 # CHOICE: 1 um of cable per count
  following_error_limit_mm: 2.0

drum:
  coil_radius_mm: 125.0        # pack is 250 mm in diameter (paper II)
  helix_pitch_mm: 42.0         # CHOICE: one base diameter plus clearance per turn
  gear_ratio: 236.0            # paper IV.B
  backlash_deg: 0.8            # paper IV.B (< 0.8 deg at the output)
  encoder_step_mm: 0.0005      # 0.5 um of feed per motor encoder step (paper IV.B)
  feed_speed_mm_s: 2.0         # approx. 0.002 m/s (paper IV.B)
  max_accel_mm_s2: 10.0        # CHOICE

cable:
  pretension_n: 20.0           # CHOICE: the slack side stays taut to 200 g in Table IV's pose (docs/as-built.md)
  tension_limit_n: 120.0       # CHOICE: 1 mm 7x7 steel rope, well below its breaking load
  stiffness_n_per_mm: 60.0     # CHOICE: axial stiffness of a cable over the arm's length

end_effector:
  mass_g: 45.0                 # paper VI.A (45 g end-effector)
  length_mm: 20.0              # CHOICE: TCP 20 mm beyond the tip disk
  cutter_diameter_mm: 1.0      # CHOICE
  spindle_max_rpm: 10000.0     # paper VI.C
  spindle_spinup_s: 1.5        # CHOICE
  cameras:
    baseline_mm: 4.0           # CHOICE: stereo baseline across the 13 mm tip
    fov_deg: 70.0              # CHOICE: horizontal field of view
    width_px: 640
    height_px: 480

payload:
  max_g: 250.0                 # paper II (min payload 0.250 kg)
  compliance_scale: 2.612      # calibrated to Table IV, see the header and skills/models/statics.py
