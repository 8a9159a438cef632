# Plant model of the second tester ("lane B"): a plausible plant for the cell configuration
# rbt_common config/cells/lane_b_tester.yaml (rollers r_r = 0.1 m, G = 32, beta = 64 deg,
# W = 6000 N, idler r_id = 0.04 m), unlike the paper's plant in every part: lighter rollers and ring
# gear, a 7.5 kW 2-pole induction motor (Kloss formula), a heavier wheel on a Magic Formula tire
# with a higher peak, realistic sensor imperfections. Used by the hold-out suite so that nothing
# is tuned to the paper's numbers. Every key is required (rbt_sim_plant/core/params.py).
# Derived: Jc = 0.15 + 2 * 1.2 = 2.55 kg m^2, Jm G^2 + Jc = 0.013 * 32^2 + 2.55 = 15.86 kg m^2,
# N = 6000 / cos(32 deg) = 7075.1 N, no-load roller speed ~ 314.16 / 32 = 9.8 rad/s (3.5 km/h).
# Peak tire force ~ 0.88 N = 6.2 kN (2.2 kN m at the wheel): a brake torque of 1800 N m (the
# paper_100 scenario) does not lock this wheel.
/**:
  ros__parameters:
    plant:
      tester:
        roller_inertia_kg_m2: 1.2        # hollow steel roller, r = 0.1 m, ~1 m long, each
        ring_gear_inertia_kg_m2: 0.15
        idler_inertia_kg_m2: 0.01        # small sensing roller (r_id = 0.04 m): 0.77 kg m^2 at the wheel
        drivetrain_viscous_nm_s_rad: 2.0 # bearing and seal losses at the roller axis
        coast_drag_nm: 20.0              # drag while the motor is off (plant default, core/params.py)
      vehicle:
        wheel_load_n: 6000.0             # true load = the cell's wheel_load_n (the axle scale is right)
        tire_radius_m: 0.35
        wheel_inertia_kg_m2: 1.4         # light-truck wheel with brake disc
        rolling_resistance_coeff: 0.015
      motor:
        model: kloss
        inertia_kg_m2: 0.013             # rotor of a 7.5 kW 2-pole motor
        kloss:
          rated_power_w: 7500.0
          rated_speed_rad_s: 304.73448739820994       # 2910 rpm
          synchronous_speed_rad_s: 314.1592653589793  # 3000 rpm: 2 poles at 50 Hz
          breakdown_torque_ratio: 3.0
          breakdown_slip: 0.0            # 0: derived from the rated point (core/params.py)
      tire:
        model: magic_formula             # PAC2002 longitudinal pure slip (rbt_common.tire)
        relaxation_length_m: 0.0         # 0: the force follows the slip instantly
        magic_formula:
          FNOMIN: 7000.0                 # nominal load [N], near this cell's N = 7075 N
          PCX1: 1.6
          PDX1: 0.88                     # peak mu at FNOMIN (paper's tire: 0.7); < sin(beta) = 0.899: no retainer (Eq. 23)
          PDX2: -0.05                    # peak mu falls with load
          PEX1: 0.5
          PKX1: 28.0                     # slip stiffness Kx = 28 Fz (198 kN per unit slip at N)
      sensors:
        roller_encoder:
          timing_jitter_s: 2.0e-6        # DAQ sampling-instant jitter, 1 sigma
        idler_encoder:
          timing_jitter_s: 2.0e-6
        load_cell:
          noise_sigma_n: 8.0             # 1 sigma (a 4 kN cell)
          bias_n: 4.0                    # zero offset of the amplifier
        wheel_switch:
          delay_s: 0.02                  # the switch closes 20 ms after the wheel arrives
          publish_period_s: 0.1
      integrator:
        substeps: 2                      # stiffer slip mode than the paper's (smaller r_id, stiffer tire)
        method: bdf2
        slip_speed_floor_m_s: 0.05
