<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cylarm_common</name>
  <version>0.1.0</version>
  <description>What the cylarm simulator and controller share: the rigid-body model of the cylindrical arm (paper Eq. 1-4) with its compiled kernels, the parameter-spec machinery behind both nodes' schemas, node start-up and exit statuses, and the interface constants (topic names, QoS, joint names, the lock-step answer tag). A controller driving a real arm needs this package, not the simulator.</description>
  <maintainer email="maintainers@cylarm.invalid">cylarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
