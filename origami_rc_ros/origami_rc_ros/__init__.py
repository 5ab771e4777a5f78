"""origami_rc_ros: physical reservoir computing with origami over ROS 2."""

__version__ = "0.1.0"
