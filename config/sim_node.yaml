# Parameters of sim_node:  sim_node --ros-args --params-file config/sim_node.yaml
# (also installed as share/sph_ros/config/sim_node.yaml). Every value below is the default of
# sph_ros/nodes/parameters.py, the one source (test/test_parameters.py checks this file against it);
# `ros2 param describe /sim_node <name>` (or the descriptors) give each one's range.
/**:
  ros__parameters:
    scene: tank                  # preset name (tank, sealed_tank, glass, bottle, ...) or a scene YAML path
    publish_rate: 30.0           # Hz, particles + particles/sim_time (+ /clock)
    real_time_factor: 1.0        # simulated s per wall s; 0 = as fast as possible
    frame_id: container          # the container frame
    output_frame: container      # container | world (points rotated by the IMU orientation)
    world_frame: world
    publish_tf: true             # /tf world_frame -> frame_id from the IMU orientation (apt ROS)
    publish_surface: false       # the liquid's surface as a Marker on `surface`
    surface_rate: 2.0            # Hz, most surfaces per wall second
    povray_dir: povray           # where ~/save_povray writes POV-Ray scenes
    reliability: reliable        # reliable (RViz default) | best_effort
    max_acceleration: 100.0      # m/s^2, longer gravity/IMU vectors are rejected
    imu_position: [0.0, 0.0, 0.0]   # m, the IMU's point in the container frame
    imu_angular_acceleration_time_constant: 0.05   # s, low-pass of the IMU's dw/dt
    pose_window: 0.1             # s, samples of container_pose fitted for its acceleration
    publish_clock: false         # true: /clock + simulated-time stamps (use_sim_time graphs)
    guard: true                  # roll a blown-up step back and retry; false: halt at the first
    record: ""                   # bag directory (rosbag2 layout, MCAP); "" = not recording
    record_rate: 0.0             # particle frames per simulated second; 0 = publish_rate
    record_flush_s: 1.0          # s, longest wait before recorded data is fsynced
    # Scene keys may be overridden (not set = the scene file's value), e.g.:
    # scene_overrides:
    #   particle_spacing: 0.02
    #   gravity: [0.0, 0.0, -9.81]
