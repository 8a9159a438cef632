# Verdict rule set (fit --rules FILE; schema: rbt_estimator/fit/verdict.py; docs/axle.md): German
# periodic inspection (HU), parking brake: the difference of the brake forces of the braked axle at
# equal times, relative to the higher one, at most 50 %; parking brake efficiency >= 16 % (the EU
# figure for cars; NZ asks 20 %).
rule_set:
  name: de_hu_parking
  efficiency_quantity: corrected
  min_efficiency: 0.16
  efficiency_severity: major
  imbalance: []
  steered_axle: false
  axle:
    brake: parking
    quantity: corrected
    max_imbalance:
      - {limit: 0.50, severity: major}
    min_efficiency: 0.16
    efficiency_severity: major
    max_ovality: []
    max_binding_fraction_of_w: []
