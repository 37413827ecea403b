# Model parameters for `drake-prosthesis models` (the defaults of drake_prosthesis.models.params).
# Human: Winter (2009) segment fractions scale height and mass.
subject:
  height_m: 1.75
  mass_kg: 75.0
  # The paper's tester is able-bodied in a bent-knee adapter: the right shank and
  # foot fold up under the thigh and ride with it.
  right_shank_foot_folded_into_thigh: true
# AMPRO3 (paper §V-A). Published: ~1 Nm peak motors, reductions 120 (knee) and 175 (ankle).
# ESTIMATES (not published): every mass, CoM location and inertia below.
prosthesis:
  estimates_note: 'AMPRO3 link masses, CoM locations and inertias are not published:
    these are estimates'
  socket_fraction_of_thigh: 0.5
  thigh_mass_kg: 1.1
  shank_mass_kg: 2.5
  foot_mass_kg: 0.6
  shank_com_fraction: 0.35
  radius_of_gyration_fraction: 0.3
  knee_reduction: 120.0
  ankle_reduction: 175.0
  motor_peak_torque_nm: 1.0
human_torque_limit_nm: 400.0
