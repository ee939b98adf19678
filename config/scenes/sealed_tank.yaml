# The tank closed by a lid: a box of the default tank's size, a third full, from which nothing can
# leave (for flips and rolls: the particle count and the mass stay as they are). Container frame,
# z up, metres.
name: sealed_tank
container:
  shape: box
  size: [0.4, 0.2, 0.3]        # inner size; the floor is at z = 0 and the lid at z = 0.3
  wall_thickness: 0.01         # sizes the default sdf_cell_size only: a closed box's walls are solid
  closed: true
fluid:
  - box: {min: [-0.2, -0.1, 0.0], max: [0.2, 0.1, 0.1]}   # the whole floor, 0.1 m deep
particle_spacing: 0.01         # -> 40 x 20 x 10 = 8000 particles, as the tank
rest_density: 1000.0
viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
# dfsph as tank_accurate (docs/scene_design.md, "The tank preset"); these per-solver keys are dfsph's.
solver: dfsph
dfsph:
  density_tolerance: 0.002
force_factor: 0.25
solvers:
  # The seed's model, as the tank's: C = 50 m^2/s^2 (sound speed 7 m/s), a fixed step under the CFL
  # limit 0.4 h / sqrt(C) = 1.1 ms, Monaghan's pressure form and an artificially high viscosity.
  muller2003:
    gas_constant: 50.0
    time_step: 0.001
    pressure_gradient: monaghan
    viscosity: 0.004
