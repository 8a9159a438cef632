# Cell controller (driver) parameters for the paper's tester. ROS parameter file: the driver node
# reads it together with the cell configuration (cell.roller_radius_m, cell.beta_rad).
# Units in the key names; slip is a fraction (0.27 = 27 %). Defaults and allowed ranges: the
# DriverConfig dataclass (rbt_driver/core/config.py) and the node's parameter descriptors.
/**:
  ros__parameters:
    driver:
      # German brake-tester guideline: actual slip at switch-off 27 +/- 3 % (inspection mode).
      slip_cutoff: 0.27
      slip_cutoff_min: 0.24
      slip_cutoff_max: 0.30
      slip_confirm_samples: 2          # 2 ms above the cut-off (rejects single-sample noise)
      # Tire-modelling mode: the wheel may lock (slip >= lockup_slip) for at most this long.
      lockup_slip: 0.95
      lockup_time_limit_s: 0.5
      # Guideline minimum under load: 4 km/h for M1/N1, 2 km/h for other classes. The paper's
      # motor (Tm - Cm w, docs/model.md E5) drops the rollers to ~3.3 km/h under a full brake,
      # so this tester can only meet the 2 km/h limit (its specification: 2-5.5 km/h, paper [46]).
      min_roller_surface_speed_under_load_m_s: 0.5556
      load_threshold_n: 500.0          # brake force above which the tester is "under load"
      min_speed_confirm_s: 0.05
      max_test_duration_s: 10.0
      # Sensor watchdog (200 Hz ticks). A stream arms with its first message; its silence limit is
      # max(its timeout below, watchdog_periods x its own period), the period being the median
      # spacing of its sensor stamps. 100 Hz blocks (10 ms): 5 periods = 50 ms, so the 0.25 s floor
      # applies: a DAQ stall of 250 ms (25 blocks) at 1 kHz is a fault, and a dead load cell is
      # detected 250-255 ms after its last block as before. The simulator is a Python process; on a
      # shared 2-core machine it was seen to pause 100-120 ms (then it catches up without losing
      # samples), so 0.1 s gave false FAULTs. A watchdog tick more than watchdog_stall_s after the
      # previous one means the driver itself was not scheduled, and only re-arms.
      sensor_timeout_s: 0.25
      watchdog_stall_s: 0.03
      watchdog_periods: 5.0
      # The 10 Hz switch: 5 x 100 ms = 0.5 s (a switch that misses 5 reports, 0.6 s, is a fault).
      presence_timeout_s: 0.25
      # A stream (sensor or estimate) not received at all this long after the driver started is a
      # FAULT ("never received"); also the cap of every silence limit. The cell's graph is up in
      # ~1-5 s on a loaded 2-core machine; the plant starts before the driver.
      stream_startup_timeout_s: 10.0
      # The estimator is the heaviest node (numpy per block): starved by other load on 2 cores it
      # was seen to fall 250 ms behind. Its slip feeds the cut-off, so it still has a limit
      # (during tests; 10 ms blocks: 5 periods = 50 ms, the floor applies).
      estimate_timeout_s: 0.5
      # The idler drops with a leaving wheel: its slip jump can stop a test an instant before the
      # switch reports; a wheel loss this soon after a cut-off is reported as a FAULT of that test.
      wheel_loss_attribution_s: 0.2
      steady_window_s: 0.3
      steady_accel_tol_rad_s2: 1.0     # 1 % of the no-load speed per time constant (0.143 s)
      spin_up_timeout_s: 8.0
      calibration_timeout_s: 8.0
      calibration_settle_s: 0.2
      min_calibration_surface_speed_m_s: 0.5
      standstill_speed_rad_s: 0.3
      peak_window_samples: 5
      # Motor authority (docs/driver.md): the heartbeat on motor/heartbeat (the plant stops the motor
      # when it is older than its motor_heartbeat_timeout_s, 0.5 s = 10 periods); motor/status must
      # show the last command taken within 0.5 s (the plant applies it at its next block and reports
      # every 0.1 s and on every change; it was seen to pause up to 0.3 s on a loaded 2-core machine).
      motor_heartbeat_period_s: 0.05
      motor_feedback_timeout_s: 0.5
      # Rollers speeding up with the motor commanded off (a motor that does not obey, a wheel driven
      # by the vehicle): fitted acceleration over 0.1 s above 5 rad/s^2 is a FAULT. Encoder
      # quantisation gives a slope noise of ~0.5 rad/s^2 (1 sigma) over 10 block means; a coasting
      # drive decelerates; a spin-up starts at ~88 rad/s^2 (12.6 rad/s / 0.143 s).
      runaway_accel_rad_s2: 5.0
      runaway_window_s: 0.1
      # an alarm raised by an event (a foreign sensor block, a foreign motor command) stays 2 s
      alarm_hold_s: 2.0
      require_calibration_for_tire_modelling: true
      calibration_requires_standstill: true
      request_calibration_fit: false   # the estimator fits Jc when cell/state leaves CALIBRATING
