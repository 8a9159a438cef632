<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rbt_tools</name>
  <version>0.1.0</version>
  <description>Diagnostic executables for a graph without the ros2 CLI (message probes, throughput), the Foxglove bridge, the per-sample bag tool and the graph-test harness.</description>
  <maintainer email="rbt@example.org">rbt developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rbt_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rbt_common</exec_depend>
  <exec_depend>rbt_bag</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- foxglove-sdk and websockets (PyPI, requirements.lock): the bridge and its tests -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
