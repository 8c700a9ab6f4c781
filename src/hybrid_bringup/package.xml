<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hybrid_bringup</name>
  <version>0.1.0</version>
  <description>Scenario files and their loader, the headless loop, the graph runner and the recorder; installs config/ as share data.</description>
  <maintainer email="robotics@example.com">Hybrid control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hybrid_common</exec_depend>
  <exec_depend>arm_sim</exec_depend>
  <exec_depend>wall_sensor</exec_depend>
  <exec_depend>hybrid_leader</exec_depend>
  <exec_depend>hybrid_follower</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- the browser view: meshcat (python3-meshcat-pip) and Pillow for the screenshot check -->
  <exec_depend>python3-meshcat-pip</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- rosbags (MCAP bag writing/reading) comes from pip: requirements.lock -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
