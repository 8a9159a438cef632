"""ROS-free pieces shared by every rbt package.

- :mod:`rbt_common.tire` — longitudinal tire curves (Julien, Magic Formula, brush, Burckhardt);
- :mod:`rbt_common.tir` — TNO ``.tir`` (PAC2002) reading and writing;
- :mod:`rbt_common.cell` — the cell configuration (what a commissioning engineer knows of a tester);
- :mod:`rbt_common.fields` — validated configuration fields (one helper for every config);
- :mod:`rbt_common.blocks` — sample blocks and motor events exchanged by the cores;
- :mod:`rbt_common.stamps` — integer-nanosecond time stamps.

Nothing here imports rclpy or message types (a test checks).
"""
