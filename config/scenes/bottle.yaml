# A closed bottle (config/meshes/bottle.stl, made by make_bottle.py there): a body 8 cm across and
# 12 cm tall, a conical shoulder and a neck 4 cm across closed at 20 cm. The mesh encloses the
# fluid, so nothing can leave it whichever way it is turned (flips, rolls). Container frame, z up, m.
name: bottle
container:
  shape: mesh
  file: ../meshes/bottle.stl     # relative to this file's folder
  fluid_side: inside
fluid:
  # 6 cm of the body: 39% of the bottle's volume
  - cylinder: {center: [0.0, 0.0], radius: 0.04, z_min: 0.0, z_max: 0.06}
particle_spacing: 0.004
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
  # limit 0.4 h / sqrt(C) = 0.45 ms, Monaghan's pressure form and an artificially high viscosity.
  muller2003:
    gas_constant: 50.0
    time_step: 0.0004
    pressure_gradient: monaghan
    viscosity: 0.002
