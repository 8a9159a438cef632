# The paper's 25 % slip case (Fig. 12). Past the tire's peak (9.1 % slip) a constant brake torque
# locks the wheel (docs/model.md E7), so the slip is held by a PI controller on the true slip:
# the torque rises at approach_rate_nm_s from 2.0 s until the slip reaches 25 % (~2.45 s), then the
# controller holds it.
scenario:
  name: paper_25
  description: slip held at 25 % from about 2.5 s; 4 s
  duration_s: 4.0
  motor: {enabled_at_start: true}
  wheel: {present_at_start: true}
  brake:
    start_s: 2.0
    profile:
      type: slip_hold
      target_slip: 0.25
      approach_rate_nm_s: 3000.0
      kp_nm: 10000.0
      ki_nm_s: 500000.0
      max_torque_nm: 3000.0
