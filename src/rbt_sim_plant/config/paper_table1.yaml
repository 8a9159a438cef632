# The paper's tester and tire (Muthoriq et al. 2023, Table 1) with the readings of
# docs/model.md: Jm = 0.01 kg m^2 (E1), r_id = 0.25 r_w (E2).
# ROS parameter file: the sim_plant node, the offline `simulate` and the estimator read it.
# Units are SI and in the key names. Derived (PlantParams properties): Jc = 3.825 kg m^2,
# Jm G^2 + Jc = 9.911 kg m^2, N = W / cos(beta/2) = 5350.4 N, T_rr = 34.13 N m.
/**:
  ros__parameters:
    tester:
      roller_radius_m: 0.12            # r_r
      idler_radius_m: 0.09125          # r_id = 0.25 r_w (docs/model.md E2)
      lever_arm_m: 0.5                 # L
      beta_rad: 1.0157816246606999     # 58.2 deg
      # roller_centre_distance_m: 0.4717   # alternative: beta from 2 asin(d / (2 (r_r + r_w)))
      gear_ratio: 24.67                # r_ring / r_pin
      roller_inertia_kg_m2: 1.8        # J_r = 2 J_w (each roller)
      ring_gear_inertia_kg_m2: 0.225   # J_ring = 0.25 J_w
      idler_inertia_kg_m2: 0.225       # J_id = 0.25 J_w
      drivetrain_viscous_nm_s_rad: 0.0 # not in the paper
    vehicle:
      wheel_load_n: 4675.0             # W
      tire_radius_m: 0.365             # r_w
      wheel_inertia_kg_m2: 0.9         # J_w
      rolling_resistance_coeff: 0.02   # f_r
    motor:
      model: paper                     # paper: Tm - Cm w (Eq. 1) | kloss: induction motor
      inertia_kg_m2: 0.01              # Jm (docs/model.md E1)
      paper:
        torque_nm: 35.7                # Tm (Eq. 2)
        viscous_nm_s_rad: 0.1137       # Cm
      kloss:
        rated_power_w: 11000.0
        rated_speed_rad_s: 308.399678827398  # 2945 rpm
        synchronous_speed_rad_s: 314.1592653589793  # 3000 rpm (2 poles, 50 Hz)
        breakdown_torque_ratio: 2.5      # T_breakdown / T_rated
        breakdown_slip: 0.0              # 0: derived from the rated point
    tire:
      model: julien                    # julien | magic_formula | brush | burckhardt
      relaxation_length_m: 0.0         # 0: force follows slip instantly
      julien:
        mu_peak: 0.7                   # mu_p
        mu_sliding: 0.5                # mu_s
        tangential_stiffness_n_m2: 4610304.0  # k_t
        contact_length_m: 0.282        # l_t (Table 1's l_c)
        deformed_front_length_m: 0.0315  # lambda
    sensors:
      sample_rate_hz: 1000.0           # DAQ rate
      block_size: 10                   # samples per message
      roller_encoder:
        counts_per_rev: 4096
        timing_jitter_s: 0.0
      idler_encoder:
        counts_per_rev: 4096
        timing_jitter_s: 0.0
      load_cell:
        noise_sigma_n: 5.0
        bias_n: 0.0
        resolution_n: 0.1              # ADC LSB
        range_min_n: -2500.0
        range_max_n: 2500.0
        lowpass_cutoff_hz: 0.0         # 0: no sensor low-pass
      wheel_switch:
        delay_s: 0.0
        publish_period_s: 0.1
    integrator:
      substeps: 1                      # internal steps per DAQ sample (step-halving: test_simulator)
      method: bdf2                     # bdf2 | euler
      slip_speed_floor_m_s: 0.05
