# The scripted session of scripts/session.sh on the simulator (rbt_driver/core/session.py: format).
# Calibration run without the wheel, wheel on, a commissioning test (drive identification), the paper's three cases (100 %, 25 %, 2.5 % slip;
# Figs. 11-13) in tire-modelling mode, one inspection-style test that ends at the slip cut-off, stop.
session:
  name: paper_session
  description: calibration without wheel; paper cases 100 %, 25 %, 2.5 % (tire modelling); inspection test
  steps:
    - {action: wheel, present: false}
    - {action: calibrate, timeout_s: 20}
    - {action: wheel, present: true}
    # commissioning test of the fresh cell: its braking data identify the drive inertia (a no-wheel run
    # cannot: docs/estimator.md); until then the estimator runs its kinematic filter and flags every
    # sample DRIVE_UNIDENTIFIED. A commissioned cell keeps the record (calibration_file) and skips this.
    - {action: test, id: commissioning, mode: tire_modelling, brake: paper_25, stop_after_s: 1.5}
    # the wheel locks ~0.6 s after the brake starts; the driver ends the test at the lock-up limit
    - {action: test, id: paper_100, mode: tire_modelling, brake: paper_100, stop_after_s: 3.0}
    # slip held at 25 % (past the tire's peak) / 2.5 % from ~0.45 s on; stopped after 1.5 s of brake
    - {action: test, id: paper_25, mode: tire_modelling, brake: paper_25, stop_after_s: 1.5}
    - {action: test, id: paper_2p5, mode: tire_modelling, brake: paper_2p5, stop_after_s: 1.5}
    # inspection: the same full brake as paper_100; the slip cut-off (27 %) ends it
    - {action: test, id: inspection, mode: inspection, brake: paper_100, stop_after_s: 3.0}
    - {action: stop}
