"""Offline tools of rbt_driver (no ROS graph needed)."""
