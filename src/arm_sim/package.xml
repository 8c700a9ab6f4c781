<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>arm_sim</name>
  <version>0.1.0</version>
  <description>Simulated 6-DOF arm of the thesis (DH model in pinocchio), wall contact physics and the plant node.</description>
  <maintainer email="robotics@example.com">Hybrid control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hybrid_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- pip: mujoco (plant.engine: mujoco) and example-robot-data (URDFs of the UR5, Panda, ...) -->
  <exec_depend>python3-mujoco-pip</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
