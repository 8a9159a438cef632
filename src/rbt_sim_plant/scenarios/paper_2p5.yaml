# The paper's 2.5 % slip case (Fig. 13): slip held at 2.5 % (before the tire's peak) by the same
# PI controller as paper_25; the torque rises from 2.0 s and the slip reaches 2.5 % near 2.4 s.
scenario:
  name: paper_2p5
  description: slip held at 2.5 % from about 2.5 s; 4 s
  duration_s: 4.0
  motor: {enabled_at_start: true}
  wheel: {present_at_start: true}
  brake:
    start_s: 2.0
    profile:
      type: slip_hold
      target_slip: 0.025
      approach_rate_nm_s: 3000.0
      kp_nm: 10000.0
      ki_nm_s: 500000.0
      max_torque_nm: 3000.0
