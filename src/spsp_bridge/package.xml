<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spsp_bridge</name>
  <version>0.1.0</version>
  <description>Bridge from spsp force commands to real holonomic robots (cmd_vel) and from motion-capture poses to robot states.</description>
  <maintainer email="spsp@example.org">spsp developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>spsp_msgs</exec_depend>
  <exec_depend>spsp_ros</exec_depend>
  <exec_depend>spsp_sim</exec_depend>

  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
