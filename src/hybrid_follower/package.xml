<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hybrid_follower</name>
  <version>0.1.0</version>
  <description>Hybrid force/motion synchronization controller (thesis eq. 4.29-4.32), the laws it is compared with, the safety layer and the follower node.</description>
  <maintainer email="robotics@example.com">Hybrid control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hybrid_common</exec_depend>
  <exec_depend>arm_sim</exec_depend>
  <exec_depend>wall_sensor</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
