# Sloshing (validation case 3 of `bench`): a tank 0.2 m long with still depth 0.1 m (h/L = 0.5, as the
# reference's unit tank scaled by 1/5), 0.04 m wide (effectively 2D, free-slip walls). The case
# tilts gravity by a few degrees, releases it and fits the first mode at the x = -L/2 wall against
# omega^2 = g k tanh(k h), k = pi / L: 11.888 rad/s, period 0.5285 s.
# Spacing h/20 -> 40 x 8 x 20 = 6400 particles.
name: sloshing
container:
  shape: box
  size: [0.2, 0.04, 0.2]
  wall_thickness: 0.01
fluid:
  - box: {min: [-0.1, -0.02, 0.0], max: [0.1, 0.02, 0.1]}
particle_spacing: 0.005
rest_density: 1000.0
viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
solver: wcsph
solvers:
  # The seed's model (`solver: muller2003`; `bench` runs its own settings): C = 50 m^2/s^2 (sound
  # speed 7 m/s), a fixed step under the CFL limit 0.4 h / sqrt(C) = 0.57 ms, Monaghan's pressure form
  # and an artificially high kinematic viscosity (it has no other damping).
  muller2003:
    gas_constant: 50.0
    time_step: 0.0004
    pressure_gradient: monaghan
    viscosity: 0.002
