# Verdict rule set (fit --rules FILE; schema: rbt_estimator/fit/verdict.py; docs/axle.md):
# Australia / New Zealand heavy vehicles: brake imbalance on an axle below 30 % (judged here as the
# equal-time difference relative to the higher force), brake force at least 3.0 kN per tonne:
# 3000 N / (1000 kg * 9.81 m/s^2) = 0.306 of the weight.
rule_set:
  name: au_nz_heavy_vehicle
  efficiency_quantity: corrected
  min_efficiency: 0.306
  efficiency_severity: major
  imbalance: []
  steered_axle: false
  axle:
    brake: service
    quantity: corrected
    max_imbalance:
      - {limit: 0.30, severity: major}
    min_efficiency: 0.306
    efficiency_severity: major
    max_ovality: []
    max_binding_fraction_of_w: []
