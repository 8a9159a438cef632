"""ROS-free core of rbt_sim_plant (no rclpy, no message types)."""
