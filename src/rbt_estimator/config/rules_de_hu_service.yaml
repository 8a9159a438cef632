# Verdict rule set (fit --rules FILE; schema: rbt_estimator/fit/verdict.py; docs/axle.md): German
# periodic inspection (HU), service brake of a car: the difference of the brake forces of one axle
# at equal times, relative to the higher one, at most 25 %; braking efficiency >= 50 %.
rule_set:
  name: de_hu_service
  efficiency_quantity: corrected
  min_efficiency: 0.50
  efficiency_severity: major
  imbalance: []                     # HU judges the equal-time difference below, not the peak ratio
  steered_axle: true
  axle:
    brake: service
    quantity: corrected
    max_imbalance:
      - {limit: 0.25, severity: major}
    min_efficiency: 0.50
    efficiency_severity: major
    max_ovality: []
    max_binding_fraction_of_w: []
