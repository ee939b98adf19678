# The default tank with dfsph at its accurate settings: 0.2% compression at steps up to 5 ms (the
# live `tank` trades density error for speed). Container frame, z up, metres.
name: tank_accurate
container:
  shape: box
  size: [0.4, 0.2, 0.3]        # inner size; the inner floor is at z = 0
  wall_thickness: 0.01
fluid:
  - box: {min: [-0.2, -0.1, 0.0], max: [0.2, 0.1, 0.1]}   # the whole floor, 0.1 m deep
# -> 40 x 20 x 10 = 8000 particles: shallow enough for the live node (fewer layers, fewer pressure
# iterations per step). A tilt reaches the floor at the high wall at 27 degrees (the rim at 45).
# Figures for this preset's choices: docs/scene_design.md, "The tank preset".
particle_spacing: 0.01
rest_density: 1000.0
# No laminar viscosity: dfsph's artificial viscosity (alpha 0.1, the default) keeps it calm, and a
# laminar one raised the compression well above the solve's tolerance.
viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
# dfsph keeps the density within 1% (issue 6's bound) at 5 ms steps, faster and more accurate here
# than the seed's muller2003 at its 1 ms step (solver: muller2003 takes the settings of
# solvers.muller2003 below). The per-solver keys at the top level (viscosity, dfsph, force_factor)
# are dfsph's.
solver: dfsph
# A compression of 0.2% on average instead of dfsph's 0.1% default: fewer iterations per step for a
# larger (still well within 1%) density error, and as calm; longer steps are not calm.
dfsph:
  density_tolerance: 0.002
force_factor: 0.25              # 0.25 sqrt(h / g) = 11 ms: the 5 ms cap (time_step_max) binds at rest
solvers:
  # The seed's model, for `solver: muller2003`: C = 50 m^2/s^2 (sound speed 7 m/s), a fixed 1 ms step
  # (CFL: 0.4 h / sqrt(C) = 1.1 ms), Monaghan's pressure form (see the README's finding) and an
  # artificially high kinematic viscosity: without one it blows up, and twice the 0.002 m^2/s that
  # keeps it whole at this spacing also brings it to rest at coarser ones (docs/scene_design.md).
  muller2003:
    gas_constant: 50.0
    time_step: 0.001
    pressure_gradient: monaghan
    viscosity: 0.004
