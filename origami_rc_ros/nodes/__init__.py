"""ROS 2 nodes (rclpy).  The only part of the package that imports ROS."""
