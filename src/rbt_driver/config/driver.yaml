# Cell controller (driver) parameters for the paper's tester. ROS parameter file: the driver node
# reads it together with the plant's parameter file (tester.roller_radius_m, tester.beta_rad).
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
      # motor (Tm - Cm w, model-notes item 5) drops the rollers to ~3.3 km/h under a full brake,
      # so this tester can only meet the 2 km/h limit (its specification: 2-5.5 km/h, paper [46]).
      min_roller_surface_speed_under_load_m_s: 0.5556
      load_threshold_n: 500.0          # brake force above which the tester is "under load"
      min_speed_confirm_s: 0.05
      max_test_duration_s: 10.0
      # A stream this silent is dead (FAULT, motor off): 25 blocks of 10 ms. The simulator is a
      # Python process; on a shared 2-core machine it was seen to pause 100-120 ms (then it catches
      # up without losing samples), so 0.1 s gave false FAULTs. Judged by a 200 Hz watchdog; a
      # watchdog tick more than watchdog_stall_s after the previous one means the driver process
      # itself was not scheduled, and only re-arms (its queued blocks are delivered first).
      sensor_timeout_s: 0.25
      watchdog_stall_s: 0.03
      presence_timeout_s: 0.5          # the switch reports every 0.1 s and on every change
      # The estimator is the heaviest node (numpy per block): starved by other load on 2 cores it
      # was seen to fall 250 ms behind. Its slip feeds the cut-off, so it still has a limit.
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
      require_calibration_for_tire_modelling: true
      calibration_requires_standstill: true
      request_calibration_fit: false   # the estimator fits Jc when cell/state leaves CALIBRATING
