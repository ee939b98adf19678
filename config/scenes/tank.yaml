# The default scene: an open box tank, a third full of water (container frame, z up, metres).
name: tank
container:
  shape: box
  size: [0.4, 0.2, 0.3]        # inner size; the inner floor is at z = 0
  wall_thickness: 0.01
fluid:
  - box: {min: [-0.2, -0.1, 0.0], max: [0.2, 0.1, 0.1]}   # the whole floor, 0.1 m deep
# -> 40 x 20 x 10 = 8000 particles, issue 6's floor for the live tank. Measured (2 cores, sim_node at
# 30 Hz, `bench node`, both at dfsph's 0.1% default tolerance): real-time factor 0.35-0.38 against
# 0.19-0.22 with the 15 cm (12000 particles, 15 layers) of the first releases; the constant-density
# solve needs 8 instead of 15 iterations per step in 10 layers. A tilt reaches the floor at the high
# wall at 27 degrees (the rim at 45).
particle_spacing: 0.01
rest_density: 1000.0
# No laminar viscosity: dfsph's artificial viscosity (alpha 0.1, the default) keeps it calm. (With
# viscosity 0.002 the measured compression was 0.5%, five times the solve's tolerance: open.)
viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
# dfsph keeps the density within 1% (issue 6's bound) at 5 ms steps. Measured on this tank (bench
# speed, 2 cores, 4 s from the lattice, at the 0.1% default tolerance): real-time factor 0.42, 0.48%
# density error, against 0.30 and 1.07% for the seed's muller2003 at its 1 ms step (scene key solver:
# muller2003 with gas_constant: 50, time_step: 0.001, pressure_gradient: monaghan gives that model).
solver: dfsph
# A compression of 0.2% on average instead of dfsph's 0.1% default: resting, 5.3 instead of 8.3
# iterations per step, density error 0.22% against 0.12%, real-time factor +9-15% (solver alone, 3
# interleaved runs), as calm over 24 s (largest speed 0.03-0.04 m/s); under a 10-degree roll or a
# sudden 20-degree tilt, 7.1-7.4 instead of 10.3-10.4 iterations. Longer steps are not calm
# (docs/speed_notes.md, fifth session).
dfsph:
  density_tolerance: 0.002
force_factor: 0.25              # 0.25 sqrt(h / g) = 11 ms: the 5 ms cap (time_step_max) binds at rest
# The seed's model, for `solver: muller2003`: C = 50 m^2/s^2 (sound speed 7 m/s), a fixed 1 ms step
# (CFL: 0.4 h / sqrt(C) = 1.1 ms), and Monaghan's pressure form (see the README's finding); it also
# needs `viscosity: 0.002` (an artificially high kinematic viscosity: without it, it blows up).
gas_constant: 50.0
time_step: 0.001
pressure_gradient: monaghan
