# Cell configuration of a second tester ("lane B"), unlike the paper's in every dimension: smaller
# rollers, shorter lever, higher gear ratio, wider contact angle, heavier wheel, coarser idler.
# Used by the hold-out accuracy suite (benchmarks/bench_holdout.py) so that nothing is tuned to
# the paper's numbers. Every key is required.
/**:
  ros__parameters:
    cell:
      roller_radius_m: 0.1
      idler_radius_m: 0.04
      lever_arm_m: 0.35
      beta_rad: 1.1170107212   # 64 deg
      gear_ratio: 32.0
      wheel_load_n: 6000.0
      sample_rate_hz: 1000.0
      block_size: 10
      roller_encoder_counts_per_rev: 4096
      idler_encoder_counts_per_rev: 2048
      load_cell_range_min_n: -4000.0
      load_cell_range_max_n: 4000.0
      load_cell_resolution_n: 0.2
      load_cell_lowpass_cutoff_hz: 200.0
