<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rubmon</name>
  <version>0.1.0</version>
  <description>Rotor rub-impact condition monitoring toolkit (the colcon package that installs rotor_common, rub_sim_node, fvs_node, diagnosis_node and sensor_bridge)</description>
  <maintainer email="rubmon@example.org">rubmon maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags and mcap have no rosdep keys: pip install them (see README). -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
