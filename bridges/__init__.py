"""Bridges to the outside world: ROS 1 bag I/O and the rospy bridge."""
