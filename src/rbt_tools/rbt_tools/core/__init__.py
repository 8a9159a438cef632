"""ROS-free cores of rbt_tools (numpy and the standard library only)."""
