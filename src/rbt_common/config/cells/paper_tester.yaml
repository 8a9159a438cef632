# Cell configuration of the paper's tester (Muthoriq et al. 2023, Table 1; docs/model.md): what a
# commissioning engineer knows of the station. Every key is required. The plant's physics
# (inertias, motor, tire, noise, bias) is NOT here: the estimator identifies it from measured data;
# only the simulator reads a plant model (rbt_sim_plant config/plant/*.yaml).
/**:
  ros__parameters:
    cell:
      roller_radius_m: 0.12              # r_r
      idler_radius_m: 0.09125            # r_id (docs/model.md: 0.25 r_w)
      lever_arm_m: 0.5                   # L, roller axis to load cell
      beta_rad: 1.0157816246606999       # 58.2 deg between the roller contact normals
      gear_ratio: 24.67                  # ring gear / pinion
      wheel_load_n: 4675.0               # W (axle scale or operator)
      sample_rate_hz: 1000.0             # DAQ rate
      block_size: 10                     # samples per message
      roller_encoder_counts_per_rev: 4096
      idler_encoder_counts_per_rev: 4096
      load_cell_range_min_n: -2500.0
      load_cell_range_max_n: 2500.0
      load_cell_resolution_n: 0.1        # ADC step
      load_cell_lowpass_cutoff_hz: 0.0            # amplifier low-pass (0 = none)
