<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- The ROS 2 package of the policy node: `ros2 run egtqc_node egtqc_node`. Built by
     CMakeLists.txt, which runs cargo (see tools/colcon/egtqc_cargo.cmake for why). -->
<package format="3">
  <name>egtqc_node</name>
  <version>0.1.0</version>
  <description>ROS 2 node egtqc_policy: serves an EG-TQC policy from a checkpoint and keeps learning from what it sees.</description>
  <maintainer email="egtqc@example.org">egtqc developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <!-- The Rust code carries its own message types; these are what it speaks on the wire. -->
  <exec_depend>egtqc_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
