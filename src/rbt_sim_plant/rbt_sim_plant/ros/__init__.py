"""Thin ROS 2 nodes of rbt_sim_plant."""
