# Spun glass (validation case `spun_cylinder` of `bench`): a plain cylinder cup, inner radius 4 cm,
# 7 cm of water, walls and base 1 cm thick (at least the kernel support at the bench's spacings),
# 64 facets, 15 cm tall so that the paraboloid of a spin stays inside. The case turns the container
# about its axis (frame_motion) and compares the free surface with z(r) = z0 + w^2 r^2 / (2 g).
# Spacing 4 mm (10 per radius, the bench's small resolution) -> 4968 particles.
name: spun_glass
container:
  shape: glass
  inner_radius: 0.04
  inner_height: 0.15
  wall_thickness: 0.01
  base_thickness: 0.01
  sections: 64
fluid:
  - cylinder: {center: [0.0, 0.0], radius: 0.04, z_min: 0.0, z_max: 0.07}
particle_spacing: 0.004
rest_density: 1000.0
viscosity: 0.0
gravity: [0.0, 0.0, -9.81]
solver: dfsph
solvers:
  # The seed's model (`solver: muller2003`; `bench` runs its own settings), as the sloshing scene's:
  # C = 50 m^2/s^2, Monaghan's pressure form, an artificially high viscosity (it has no other damping).
  muller2003:
    gas_constant: 50.0
    time_step: 0.0004
    pressure_gradient: monaghan
    viscosity: 0.002
