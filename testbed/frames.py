"""The robot's tf frame names, shared by the lidar, the bags and the ROS bridge."""

# The tf frames of a trial's odometry (ODOM_FRAME -> BASE_FRAME) and lidar (BASE_FRAME ->
# LASER_FRAME), in bags and on the bridge's topics alike.
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
LASER_FRAME = "base_laser"
