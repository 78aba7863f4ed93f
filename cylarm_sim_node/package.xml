<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cylarm_sim_node</name>
  <version>0.1.0</version>
  <description>Simulator of the 3-DOF cylindrical arm (one revolute, two prismatic joints): dynamics, held-effort integration and a ROS 2 node that behaves like an arm driven by ros2_control.</description>
  <maintainer email="maintainers@cylarm.invalid">cylarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cylarm_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <!-- mujoco (PyPI) is optional at run time: only engine:=mujoco needs it, and the node
       refuses that engine with the install command when it is missing. The tests need it. -->
  <test_depend>python3-mujoco</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
