"""rbt_tools."""
