<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- The ROS 2 package of the simulation bridge: `ros2 run sim_bridge sim_bridge`. Built by
     CMakeLists.txt, which runs cargo (see tools/colcon/egtqc_cargo.cmake for why). -->
<package format="3">
  <name>sim_bridge</name>
  <version>0.1.0</version>
  <description>ROS 2 node that runs an egtqc MuJoCo task as a stand-in for robot hardware.</description>
  <maintainer email="egtqc@example.org">egtqc developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <!-- The Rust code carries its own message types; these are what it speaks on the wire. -->
  <exec_depend>egtqc_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
