"""ROS-side helpers shared by every PAM/POGO node (the core library stays free of rclpy)."""
