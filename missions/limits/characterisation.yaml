# Pass/fail limits for `onwing characterise` (edit a copy and pass it with --limits FILE).
# The paper's published figures are shown beside each result in the report; these limits are
# what this shop accepts before an arm goes near a customer's engine.
payload:
  max_slope_mm_per_g: 0.12     # tip deflection per gram at the Table IV pose (paper: ~0.105)
  min_r2: 0.98                 # linearity of deflection against load
  paper_tolerance_pct: 5.0     # each load's deflection within this of Table IV
navigation:
  max_deviation_mm: 10.0       # paper: +-10 mm along a 1000 mm path
  max_rms_mm: 5.0
pose:
  max_ap_mm: 1.0               # paper: max 1 mm positioning error at the target
  max_rp_mm: 0.5
positioning:
  max_error_mm: 1.0            # paper VI.C: max 1 mm end positioning error (tracked TCP against the model's)
arc:
  max_profile_error_mm: 0.2    # paper VI.C: 0.2 mm on a machined circular arc (its mean offset removed)
