<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>diagnosis_node</name>
  <version>0.1.0</version>
  <description>Rub-impact diagnosis node (diagnostic_msgs and rub/severity)</description>
  <maintainer email="rubmon@example.org">rubmon maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>fvs_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags and mcap have no rosdep keys: pip install them (see README). -->
  <exec_depend>rotor_common</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
