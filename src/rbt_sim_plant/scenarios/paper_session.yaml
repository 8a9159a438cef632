# A whole session: calibration run without the wheel (0-3 s, as paper_spinup_no_wheel), motor off
# at 3.0 s, the wheel (at rest) is put on the coasting rollers at 3.2 s, motor on again at 3.2 s,
# then the paper_100 brake ramp 0 -> 1800 N m from 5.2 s to 5.7 s; end at 7.2 s.
scenario:
  name: paper_session
  description: calibration without wheel, then the 100 % slip wheel test
  duration_s: 7.2
  motor:
    enabled_at_start: true
    events: [{t_s: 3.0, enabled: false}, {t_s: 3.2, enabled: true}]
  wheel:
    present_at_start: false
    events: [{t_s: 3.2, present: true, omega_rad_s: 0.0}]
  brake:
    start_s: 5.2
    profile: {type: ramp, from_nm: 0.0, to_nm: 1800.0, duration_s: 0.5}
