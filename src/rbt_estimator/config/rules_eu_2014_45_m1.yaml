# Verdict rule set (fit --rules FILE; schema: rbt_estimator/fit/verdict.py; docs/axle.md): EU
# Directive 2014/45/EU, Annex I, roller brake tester, service brake of a car (M1).
# - a wheel's brake effort below 70 % of the other wheel's on its axle: major; below 50 % on a
#   steered axle: dangerous (the peak ratio of the two wheels' brake forces);
# - braking efficiency >= 50 % (vehicles first registered after 2012: >= 58 %; set min_efficiency
#   here and under axle: to 0.58 for them).
rule_set:
  name: eu_2014_45_m1_service
  efficiency_quantity: corrected
  min_efficiency: 0.50
  efficiency_severity: major
  imbalance:
    - {min_ratio: 0.70, severity: major}
    - {min_ratio: 0.50, severity: dangerous, steered_axle_only: true}
  steered_axle: true
  axle:
    brake: service
    quantity: corrected
    max_imbalance: []               # the directive judges the ratio of the efforts, not the equal-time difference
    min_efficiency: 0.50            # (F_L + F_R) / (W_L + W_R) of the axle (a vehicle's needs every axle)
    efficiency_severity: major
    max_ovality: []                 # "fluctuation" is a defect when excessive: the directive gives no number
    max_binding_fraction_of_w: []   # "binding" likewise: reported, judged only with a number here
