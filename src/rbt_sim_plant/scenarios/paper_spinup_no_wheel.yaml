# Calibration run (paper Sec. 4.2, Fig. 14a-b): no wheel, motor on at t = 0 from rest.
# Steady roller surface speed 5.498 km/h, 95 % of it after 0.43 s (docs/model.md).
scenario:
  name: paper_spinup_no_wheel
  description: no wheel on the rollers; motor on at t = 0 from rest; 3 s
  duration_s: 3.0
  initial: {roller_omega_rad_s: 0.0, wheel_omega_rad_s: 0.0}
  motor: {enabled_at_start: true}
  wheel: {present_at_start: false}
  brake: {profile: {type: none}}
