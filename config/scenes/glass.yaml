# A drinking glass with real walls (a non-convex container), two-thirds full.
name: glass
container:
  shape: glass
  inner_radius: 0.035
  inner_height: 0.11      # the cavity spans z in [0, 0.11]; the base occupies z in [-0.01, 0]
  wall_thickness: 0.004
  base_thickness: 0.01
  sections: 48
  sdf_cell_size: 0.002    # half the wall thickness
fluid:
  - cylinder: {center: [0.0, 0.0], radius: 0.035, z_min: 0.0, z_max: 0.07333333333333333}   # 2/3 of 0.11 m
particle_spacing: 0.004
rest_density: 1000.0
gas_constant: 50.0
# An artificially high kinematic viscosity (water: 1e-6 m^2/s) for a stable, calm interactive fluid.
viscosity: 0.002
time_step: 0.0002
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
