<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cylarm_tuner</name>
  <version>0.1.0</version>
  <description>Offline tools for the cylindrical arm: the batched in-process episode runner and metrics, the Whale Optimization Algorithm tuner, and the controller comparison report.</description>
  <maintainer email="maintainers@cylarm.invalid">cylarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>cylarm_common</exec_depend>
  <exec_depend>cylarm_sim_node</exec_depend>
  <exec_depend>cylarm_controller_node</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>domain_coordinator</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-casadi</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- campaigns: tunes as tasks on a Dask cluster -->
  <exec_depend>python3-distributed</exec_depend>
  <!-- bags: the MCAP container (pip: mcap) -->
  <exec_depend>python3-mcap</exec_depend>

  <!-- optional at run time (the native-vs-MuJoCo figures); the tests need it -->
  <test_depend>python3-mujoco</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
