"""ROS-free core of rbt_driver (no rclpy, no message types)."""
