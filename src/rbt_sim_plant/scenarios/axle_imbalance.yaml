# An axle (two stations, /rbt/left and /rbt/right, rbt_sim_plant/core/axle.py): calibration run
# without wheels (0-3 s, as paper_session), motor off at 3.0 s, both wheels (at rest) put on at
# 3.2 s with the motor on again, rolling with the brakes released until 6.5 s, then one pedal ramp
# 0 -> 2400 N m over 2 s. The right brake delivers 70 % of the left's torque (a 30 % imbalance):
# the left wheel locks first (about 7.6 s), the right one about 0.5 s later. 9.5 s.
scenario:
  name: axle_imbalance
  description: axle, right brake 70 % of the left; pedal ramp to lock; 9.5 s
  duration_s: 9.5
  motor:
    enabled_at_start: true
    events: [{t_s: 3.0, enabled: false}, {t_s: 3.2, enabled: true}]
  wheel:
    present_at_start: false
    events: [{t_s: 3.2, present: true, omega_rad_s: 0.0}]
  brake:
    start_s: 6.5
    profile: {type: ramp, from_nm: 0.0, to_nm: 2400.0, duration_s: 2.0}
  axle:
    left: {brake_gain: 1.0}
    right: {brake_gain: 0.7}
