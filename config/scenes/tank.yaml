# The default scene, made for the live node: an open box tank, a third full of water, with the
# fastest settings that keep the average compression under 1% at rest and under a 10-degree roll
# (docs/live_solver_study.md). tank_accurate is the same tank at dfsph's accurate settings.
# Container frame, z up, metres.
name: tank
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
# dfsph with steps up to 6 ms and a 0.4% tolerance met by as few as one iteration of each solve:
# the fewest pressure iterations per simulated second that keep the resting surface calm (longer
# steps or a looser tolerance make it fizz); pbf, the solver built for large steps, needs more work
# per second for the same compression on this tank (docs/live_solver_study.md). The per-solver keys
# at the top level (viscosity, dfsph, force_factor, time_step_max) are dfsph's; solvers.muller2003
# below holds the seed model's.
solver: dfsph
dfsph:
  density_tolerance: 0.004
  min_iterations: 1
  min_divergence_iterations: 1
time_step_max: 0.006
force_factor: 0.25              # 0.25 sqrt(h / g) = 11 ms: the 6 ms cap binds at rest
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
