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
      slip_confirm_samples: 3          # 3 ms above the cut-off (rejects single-sample noise)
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
      # 10 blocks of 10 ms: a stream this silent is dead (FAULT, motor off).
      sensor_timeout_s: 0.1
      presence_timeout_s: 0.5          # the switch reports every 0.1 s and on every change
      estimate_timeout_s: 0.25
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
