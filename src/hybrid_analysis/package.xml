<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hybrid_analysis</name>
  <version>0.1.0</version>
  <description>Metrics, bag analysis, plots and report of runs, the stability tool of the sampled contact loop and the controller comparison engine.</description>
  <maintainer email="robotics@example.com">Hybrid control team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hybrid_common</exec_depend>
  <exec_depend>arm_sim</exec_depend>
  <exec_depend>wall_sensor</exec_depend>
  <exec_depend>hybrid_leader</exec_depend>
  <exec_depend>hybrid_follower</exec_depend>
  <exec_depend>hybrid_bringup</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- rosbags (MCAP bag reading) and dask/distributed (the sweep engine) come from pip: requirements.lock -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
