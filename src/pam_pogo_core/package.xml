<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_pogo_core</name>
  <version>0.1.0</version>
  <description>ROS-free algorithms of the PAM/POGO workcell: geometry, pneumatics, simulated walker, kinematics, control, phase synchronization, safety monitors, bags, analysis, motion planning.</description>
  <maintainer email="maintainers@pam-pogo.dev">PAM/POGO workcell maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
