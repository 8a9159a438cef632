# Device settings of the `daq` node for the PLC emulator (rbt_sim_plant plc_emulator) on this host.
# ROS parameter file: the node reads it together with the cell configuration (--params-file twice).
# Keys, units and ranges: DaqConfig (rbt_driver/core/daq_config.py) and docs/device.md. For a real
# tester PLC copy this file and set its address and the load-cell amplifier's commissioned scaling;
# scripts/launch_cell.sh --device HOST:PORT overrides daq.host and daq.port.
/**:
  ros__parameters:
    daq:
      host: 127.0.0.1                  # the PLC's address (launch_cell.sh passes the emulator's port)
      port: 1502
      unit_id: 1
      # load-cell amplifier: force = (raw - adc_zero_counts) * adc_gain_n_per_count. The emulator's
      # amplifier (plc_emulator --adc-gain-n-per-count / --adc-zero-counts) uses these defaults:
      # one count per 0.1 N, the cell's load_cell_resolution_n, zero at 8000 counts.
      adc_gain_n_per_count: 0.1
      adc_zero_counts: 8000.0
      # poll design (docs/device.md): a 10 ms cycle reads the ~10 new samples of a 1 kHz ring in
      # one request of at most 15 slots (120 registers) and writes the heartbeat every cycle.
      poll_period_s: 0.01
      samples_per_read: 15
      request_timeout_s: 0.5
      reconnect_period_s: 0.1
      status_period_s: 0.2
      max_encoder_speed_rad_s: 1000.0
      wheel_switch_publish_period_s: 0.1
      io_cpu: -1                       # any CPU (launch_cell.sh --device emulator pins it with the emulator)
