# The paper's plant (paper_plant.yaml: Muthoriq et al. 2023, Table 1, readings of docs/model.md)
# with an 11 kW, 2-pole induction motor (Kloss formula) instead of the paper's motor law: the
# paper's Tm - Cm w_m delivers only ~0.6 N m at its rated 2945 rpm, ~50x softer than a real motor
# of that size (docs/model.md E5). Use it with rbt_common config/cells/paper_tester.yaml.
# Every key is required (rbt_sim_plant/core/params.py).
/**:
  ros__parameters:
    plant:
      tester:
        roller_inertia_kg_m2: 1.8        # J_r = 2 J_w (Table 1), each roller
        ring_gear_inertia_kg_m2: 0.225   # J_ring = 0.25 J_w (Table 1)
        idler_inertia_kg_m2: 0.225       # J_id = 0.25 J_w (Table 1)
        drivetrain_viscous_nm_s_rad: 0.0 # not in the paper
        # not in the paper (its rollers would coast forever): drag while the motor is off,
        # the plant default 20 N m (rbt_sim_plant core/params.py): rest ~6 s after switch-off
        coast_drag_nm: 20.0
      vehicle:
        wheel_load_n: 4675.0             # W (Table 1)
        tire_radius_m: 0.365             # r_w (Table 1)
        wheel_inertia_kg_m2: 0.9         # J_w (Table 1)
        rolling_resistance_coeff: 0.02   # f_r (Table 1)
      motor:
        model: kloss                     # T = 2 T_b / (s/s_b + s_b/s), s = (w_sync - w_m)/w_sync
        inertia_kg_m2: 0.01              # Jm (docs/model.md E1)
        kloss:
          rated_power_w: 11000.0         # Table 1's 11 kW
          rated_speed_rad_s: 308.399678827398         # 2945 rpm (Eq. 2; docs/model.md E5)
          synchronous_speed_rad_s: 314.1592653589793  # 3000 rpm: 2 poles at 50 Hz
          breakdown_torque_ratio: 2.5    # T_breakdown / T_rated, typical of IEC design N motors
          breakdown_slip: 0.0            # 0: derived from the rated point (core/params.py)
      tire:
        model: julien                    # Eqs. 28-37 (docs/model.md E6)
        relaxation_length_m: 0.0
        julien:
          mu_peak: 0.7
          mu_sliding: 0.5
          tangential_stiffness_n_m2: 4610304.0
          contact_length_m: 0.282        # l_t, Table 1's l_c (docs/model.md E8)
          deformed_front_length_m: 0.0315
      sensors:
        roller_encoder:
          timing_jitter_s: 0.0
        idler_encoder:
          timing_jitter_s: 0.0
        load_cell:
          noise_sigma_n: 5.0
          bias_n: 0.0
        wheel_switch:
          delay_s: 0.0
          publish_period_s: 0.1
      integrator:
        substeps: 1
        method: bdf2
        slip_speed_floor_m_s: 0.05
