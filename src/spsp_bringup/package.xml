<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spsp_bringup</name>
  <version>0.1.0</version>
  <description>Bringing an spsp swarm up: the launcher (the sim node or the bridge, one policy node per robot, a bag recorder) and the demo (a recorded run and its trajectory plot).</description>
  <maintainer email="spsp@example.org">spsp developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>spsp_bridge</exec_depend>
  <exec_depend>spsp_policy</exec_depend>
  <exec_depend>spsp_msgs</exec_depend>
  <exec_depend>spsp_ros</exec_depend>
  <exec_depend>spsp_sim</exec_depend>

  <exec_depend>rclpy</exec_depend>

  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
