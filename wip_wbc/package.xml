<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wip_wbc</name>
  <version>0.1.0</version>
  <description>Full-body WIP humanoid model on Pinocchio (eqs. 1-5), RES-CLF-QP operational-space controller (eqs. 7-28) on proxsuite, weighted-QP baseline, state estimator.</description>
  <maintainer email="wip-wbc@example.org">WIP whole-body control team</maintainer>
  <license>BSD-3-Clause</license>

  <!-- the compiled tick (src/, built by setup.py's CMake build_ext) -->
  <build_depend>cmake</build_depend>
  <build_depend>eigen</build_depend>
  <build_depend>pinocchio</build_depend>
  <build_depend>proxsuite</build_depend>
  <build_depend>pybind11-dev</build_depend>
  <build_depend>python3-dev</build_depend>

  <exec_depend>wip_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>proxsuite</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
