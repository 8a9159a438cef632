"""rbt_bag."""
