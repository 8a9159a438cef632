"""rbt_bag: ROS-free rosbag2-compatible MCAP bags (write, read, recover).

Modules: :mod:`rbt_bag.types` (type store, ros2msg schemas), :mod:`rbt_bag.writer`
(:class:`BagWriter`; MCAP records packed by :mod:`rbt_bag._mcap`), :mod:`rbt_bag.reader`
(:func:`open_bag`, reading through rosbags), :mod:`rbt_bag.cdr` (column-wise CDR decoding and
encoding), :mod:`rbt_bag.recover` (:func:`recover`), :mod:`rbt_bag.qos` (offered_qos_profiles),
:mod:`rbt_bag.errors`. Nothing here imports rclpy.
"""
