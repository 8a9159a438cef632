"""rbt_bag: ROS-free rosbag2-compatible MCAP bags (write, read, recover).

Modules: :mod:`rbt_bag.types` (type store, ros2msg schemas), :mod:`rbt_bag.writer`
(:class:`BagWriter`), :mod:`rbt_bag.reader` (:func:`open_bag`), :mod:`rbt_bag.recover`
(:func:`recover`), :mod:`rbt_bag.qos` (offered_qos_profiles), :mod:`rbt_bag.errors`.
Nothing here imports rclpy.
"""
