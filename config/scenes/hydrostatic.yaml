# Hydrostatic tank (after Adami et al. 2012 and PySPH's hydrostatic_tank): water at rest, 0.1 m deep,
# in a 0.1 m x 0.1 m box; validation case 1 of `bench` (the pressure profile against rho g (H - z)).
# Spacing H/20 -> 20 x 20 x 20 = 8000 particles.
name: hydrostatic
container:
  shape: box
  size: [0.1, 0.1, 0.15]
  wall_thickness: 0.01
fluid:
  - box: {min: [-0.05, -0.05, 0.0], max: [0.05, 0.05, 0.1]}
particle_spacing: 0.005
rest_density: 1000.0
viscosity: 0.0               # water's 1e-6 m^2/s is negligible here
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
