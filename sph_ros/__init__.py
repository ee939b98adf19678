"""sph_ros: a live SPH fluid for ROS 2."""
