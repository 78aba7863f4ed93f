<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cylarm_controller_node</name>
  <version>0.1.0</version>
  <description>Sliding-mode controllers for the cylindrical arm (SMC, type-1 and interval type-2 fuzzy SMC), their parameter schema, and a ROS 2 node that runs them with live, validated parameters.</description>
  <maintainer email="maintainers@cylarm.invalid">cylarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the nominal model the law inverts and the node plumbing; not the simulator -->
  <exec_depend>cylarm_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-llvmlite</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
