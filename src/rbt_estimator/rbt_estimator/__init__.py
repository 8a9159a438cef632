"""rbt_estimator."""
