<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spsp_sim</name>
  <version>0.1.0</version>
  <description>Batched torch simulators of the sheep food collection and wolves predation tasks, a pymunk world with the same task logic, and the ROS 2 simulator node.</description>
  <maintainer email="spsp@example.org">spsp developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>spsp_msgs</exec_depend>
  <exec_depend>spsp_ros</exec_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pymunk</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
