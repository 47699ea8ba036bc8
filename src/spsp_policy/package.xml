<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spsp_policy</name>
  <version>0.1.0</version>
  <description>SPSP and TRANSFER swarm policies: networks, PPO training, evaluation, and the per-robot ROS 2 policy node.</description>
  <maintainer email="spsp@example.org">spsp developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>spsp_msgs</exec_depend>
  <exec_depend>spsp_ros</exec_depend>
  <exec_depend>spsp_sim</exec_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-safetensors</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
