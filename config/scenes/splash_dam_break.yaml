# SPlisHSPlasH 2.19's DamBreakModel scene (data/Scenes/DamBreakModel.json of the pysplishsplash
# wheel), for the side-by-side speed comparison of `bench speed --scene splash_dam_break` (see
# ../shared/peers/). SPlisHSPlasH's y-up frame becomes this z-up one:
#  - a 4 x 3 x 1.5 m box (its UnitBox scaled [4, 3, 1.5], y up) -> size [4, 1.5, 3], floor at z = 0;
#  - particle radius 0.025 m -> spacing 0.05 m, support 4 radii = 0.1 m (effective_radius 2 spacings);
#  - its fluid block fills 19 x 19 x 19 = 6859 particles, 0.05 m from the floor and the x = -2 wall;
#  - DFSPH: maxError 0.05 % and maxErrorV 0.1 % (average density and divergence errors), 2 to 100
#    iterations of the density solve, 1 to 100 of the divergence solve (its TimeStepDFSPH.cpp runs at
#    least 1 divergence iteration whatever minIterations says), divergence solver on;
#  - "Standard" viscosity 0.01 m^2/s (our laminar viscosity is the same model), no artificial viscosity;
#  - cflMethod 1 with cflFactor 1: dt = 0.4 (2 r) / v_max = 0.2 h / v_max, capped at 5 ms.
# Walls: SPlisHSPlasH uses volume maps; here the default wall particles.
name: splash_dam_break
container:
  shape: box
  size: [4.0, 1.5, 3.0]
  wall_thickness: 0.1
fluid:
  - box: {min: [-1.95, -0.475, 0.05], max: [-1.0, 0.475, 1.0]}
particle_spacing: 0.05
rest_density: 1000.0
viscosity: 0.01
artificial_viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
solver: dfsph
cfl_factor: 0.2
time_step_max: 0.005
dfsph:
  density_tolerance: 0.0005
  divergence_tolerance: 0.001
  min_iterations: 2
  min_divergence_iterations: 1
  max_iterations: 100
# The per-solver keys above (viscosity, artificial_viscosity, cfl_factor, time_step_max, dfsph) are
# the SPlisHSPlasH scene's DFSPH settings.
solvers:
  # The seed's model (`solver: muller2003`): C = 2000 m^2/s^2, a sound speed of 45 m/s, ten times
  # the free-fall speed over the column's 0.95 m; a fixed step under the CFL limit 0.4 h / sqrt(C)
  # = 0.9 ms; Monaghan's pressure form. At this pressure scale the seed's negative pressures at the
  # free surface tear it apart and blow the run up, so they are clamped, and a viscosity five times
  # SPlisHSPlasH's calms the start (docs/scene_design.md).
  muller2003:
    gas_constant: 2000.0
    time_step: 0.0005
    pressure_gradient: monaghan
    clamp_negative_pressure: true
    viscosity: 0.05
