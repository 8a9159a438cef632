# The paper's 100 % slip case (Fig. 11): wheel on, motor on at t = 0, brake torque ramp
# 0 -> 1800 N m from 2.0 s to 2.5 s (the paper does not publish its ramp; docs/model.md: a 0.5 s ramp
# gives a minimum roller speed of ~3.4 km/h). The wheel locks.
scenario:
  name: paper_100
  description: wheel test to lock; brake ramp 0 -> 1800 N m over 2.0-2.5 s; 4 s
  duration_s: 4.0
  initial: {roller_omega_rad_s: 0.0, wheel_omega_rad_s: 0.0}
  motor: {enabled_at_start: true}
  wheel: {present_at_start: true}
  brake:
    start_s: 2.0
    profile: {type: ramp, from_nm: 0.0, to_nm: 1800.0, duration_s: 0.5}
