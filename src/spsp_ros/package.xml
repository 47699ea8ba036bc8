<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spsp_ros</name>
  <version>0.1.0</version>
  <description>The ROS layer every spsp node shares: topic names, QoS profiles, conversion between robot reports and spsp_msgs, and the node lifecycle (executor, Ctrl-C, exit codes).</description>
  <maintainer email="spsp@example.org">spsp developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>spsp_msgs</exec_depend>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>

  <exec_depend>python3-numpy</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
