"""ROS-free algorithms of the PAM/POGO workcell. Nothing here imports rclpy."""
