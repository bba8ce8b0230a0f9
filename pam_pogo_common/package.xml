<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_pogo_common</name>
  <version>0.1.0</version>
  <description>ROS-side helpers shared by the PAM/POGO nodes: topic names, QoS profiles, parameter declaration and validation, the node main() and the multi-process launcher.</description>
  <maintainer email="maintainers@pam-pogo.dev">PAM/POGO workcell maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>pam_pogo_msgs</exec_depend>
  <exec_depend>pam_pogo_core</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
