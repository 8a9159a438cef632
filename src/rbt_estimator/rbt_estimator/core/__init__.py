"""ROS-free core of rbt_estimator (no rclpy, no message types)."""
