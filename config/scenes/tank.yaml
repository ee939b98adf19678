# The default scene: an open box tank, half full of water (container frame, z up, metres).
name: tank
container:
  shape: box
  size: [0.4, 0.2, 0.3]        # inner size; the inner floor is at z = 0
  wall_thickness: 0.01
fluid:
  - box: {min: [-0.2, -0.1, 0.0], max: [0.2, 0.1, 0.15]}   # the whole floor, 0.15 m deep
particle_spacing: 0.01          # -> 40 x 20 x 15 = 12000 particles
rest_density: 1000.0
gas_constant: 50.0
# An artificially high kinematic viscosity (water: 1e-6 m^2/s) for a stable, calm interactive fluid.
viscosity: 0.002
time_step: 0.001               # CFL: 0.4 h / sqrt(C) = 1.1 ms
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
# The seed's pressure force carries half the pressure gradient (a resting column holds 2 rho g H);
# Monaghan's form gives the hydrostatic pressure rho g H that a pressure sensor would read.
pressure_gradient: monaghan
