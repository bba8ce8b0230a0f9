<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_pogo_control</name>
  <version>0.1.0</version>
  <description>Kinematics, force/PD controller, phase estimation and replay, session recorder and the pam-pogo workcell CLI.</description>
  <maintainer email="maintainers@pam-pogo.dev">PAM/POGO workcell maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>pam_pogo_msgs</exec_depend>
  <exec_depend>pam_pogo_core</exec_depend>
  <exec_depend>pam_pogo_common</exec_depend>
  <exec_depend>pam_pogo_sim</exec_depend>
  <exec_depend>pam_pogo_safety</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
