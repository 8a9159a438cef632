"""Tire fitting, verdicts and the test report, ROS-free.

    models   the fitted tire models (the simulator's curve functions), least-squares fit, CIs, AIC/BIC
    points   brake-test windows and mu-slip points from estimator output (both normalisations)
    tir      PAC2002 .tir property file export / parse
    verdict  configurable verdict rule sets (efficiency, left/right imbalance, the axle measures)
    axle     the axle test: left and right stations paired by time; imbalance, ovality, binding
    bagio    reading a bag (rosbags types stored in the bag) into arrays and estimator blocks
    pipeline one bag -> tests, fits, truth errors; the batch over many bags
    report   report.json, points CSV, PNG plots, self-contained HTML
"""
