<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- The ROS 2 package `egtqc` (crate egtqc_cli): the `egtqc` command and the launch files,
     `ros2 run egtqc egtqc ...`, `ros2 launch egtqc system.launch.yaml ...`. Built by
     CMakeLists.txt, which runs cargo (see tools/colcon/egtqc_cargo.cmake for why). -->
<package format="3">
  <name>egtqc</name>
  <version>0.1.0</version>
  <description>The egtqc command (train, eval, bag, launch, demo, ...) and the launch files of the egtqc nodes.</description>
  <maintainer email="egtqc@example.org">egtqc developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <!-- The launch files start these. -->
  <exec_depend>egtqc_node</exec_depend>
  <exec_depend>sim_bridge</exec_depend>
  <exec_depend>egtqc_msgs</exec_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
