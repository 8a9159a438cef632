# An axle (rbt_sim_plant/core/axle.py) for the fluctuation and drag measures: calibration run
# without wheels (0-3 s), wheels on at 3.2 s, rolling with the brakes released until 6.5 s (the
# left brake binds with 25 N m: 68 N at the tire on top of the rolling resistance f_r W = 93.5 N),
# then the pedal to 700 N m in 0.5 s, held 4.5 s (about two wheel revolutions at ~3 rad/s), and
# released over 0.3 s. The left disc's torque fluctuates +-15 % once per wheel revolution, the
# right one's +-5 %. 12.5 s.
scenario:
  name: axle_ovality_binding
  description: axle, left disc ovality 15 % and binding 25 N m, right ovality 5 %; pedal hold 4.5 s; 12.5 s
  duration_s: 12.5
  motor:
    enabled_at_start: true
    events: [{t_s: 3.0, enabled: false}, {t_s: 3.2, enabled: true}]
  wheel:
    present_at_start: false
    events: [{t_s: 3.2, present: true, omega_rad_s: 0.0}]
  brake:
    start_s: 6.5
    profile:
      type: segments
      segments:
        - ramp: {to_nm: 700.0, duration_s: 0.5}
        - hold: {duration_s: 4.5}
        - ramp: {to_nm: 0.0, duration_s: 0.3}
  axle:
    left:
      brake_gain: 1.0
      ovality: {amplitude: 0.15, phase_rad: 0.5}
      binding_torque_nm: 25.0
    right:
      brake_gain: 1.0
      ovality: {amplitude: 0.05, phase_rad: 2.0}
