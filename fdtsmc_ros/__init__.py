"""Fast decoupled terminal sliding-mode control on ROS 2."""
