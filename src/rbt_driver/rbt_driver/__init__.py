"""rbt_driver."""
