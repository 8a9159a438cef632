# Plant model of the paper's tester and tire (Muthoriq et al. 2023, Table 1, with the readings of
# docs/model.md, errata E1..E9): what only the simulator knows. Use it with the cell configuration
# rbt_common config/cells/paper_tester.yaml (geometry, encoders, load-cell range and resolution,
# DAQ rate, block size and the wheel load the tester is told live there, not here).
# Every key is required (rbt_sim_plant/core/params.py). Derived (PlantParams properties):
# Jc = J_ring + 2 J_r = 3.825 kg m^2 (Eq. 43), Jm G^2 + Jc = 9.911 kg m^2,
# N = W / cos(beta/2) = 5350.4 N (Eq. 15), T_rr = f_r W r_w = 34.13 N m.
/**:
  ros__parameters:
    plant:
      tester:
        roller_inertia_kg_m2: 1.8        # J_r = 2 J_w (Table 1), each roller
        ring_gear_inertia_kg_m2: 0.225   # J_ring = 0.25 J_w (Table 1)
        idler_inertia_kg_m2: 0.225       # J_id = 0.25 J_w (Table 1)
        drivetrain_viscous_nm_s_rad: 0.0 # not in the paper: no bearing loss
        # not in the paper (its rollers would coast forever): drag while the motor is off,
        # the plant default 20 N m (rbt_sim_plant core/params.py): rest ~6 s after switch-off
        coast_drag_nm: 20.0
      vehicle:
        wheel_load_n: 4675.0             # W (Table 1): the true load equals what the tester is told
        tire_radius_m: 0.365             # r_w (Table 1)
        wheel_inertia_kg_m2: 0.9         # J_w (Table 1)
        rolling_resistance_coeff: 0.02   # f_r (Table 1)
      motor:
        model: paper                     # the paper's motor law T = Tm - Cm w_m (Eq. 1)
        inertia_kg_m2: 0.01              # Jm: Table 1's 0.01, not the text's 0.001 (docs/model.md E1)
        paper:
          torque_nm: 35.7                # Tm (Eq. 2)
          viscous_nm_s_rad: 0.1137       # Cm (Eq. 2); no-load point Tm/Cm = 314 rad/s (docs/model.md E5)
      tire:
        model: julien                    # the paper's Julien-theory curve (Eqs. 28-37, docs/model.md E6)
        relaxation_length_m: 0.0         # the paper has none: the force follows the slip instantly
        julien:
          mu_peak: 0.7                   # mu_p (Table 1)
          mu_sliding: 0.5                # mu_s (Table 1)
          tangential_stiffness_n_m2: 4610304.0  # k_t (Table 1)
          contact_length_m: 0.282        # l_t, Table 1's l_c (docs/model.md E8)
          deformed_front_length_m: 0.0315  # lambda (Table 1)
      sensors:                           # the paper's sensors are ideal; these make them realistic
        roller_encoder:
          timing_jitter_s: 0.0
        idler_encoder:
          timing_jitter_s: 0.0
        load_cell:
          noise_sigma_n: 5.0             # 1 sigma (not in the paper)
          bias_n: 0.0
        wheel_switch:
          delay_s: 0.0
          publish_period_s: 0.1          # live node: state re-published every 0.1 s
      integrator:
        substeps: 1                      # internal steps per DAQ sample (step halving: test_simulator)
        method: bdf2                     # bdf2 | euler
        slip_speed_floor_m_s: 0.05       # slip denominator floor near standstill
