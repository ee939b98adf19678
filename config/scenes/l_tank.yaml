# An L-shaped tank from a mesh file (config/meshes/l_tank.stl, made by make_l_tank.py there): the
# mesh is the vessel's material, the fluid lives in its L-shaped cavity (z up, metres).
name: l_tank
container:
  shape: mesh
  file: ../meshes/l_tank.stl     # relative to this file's folder
  fluid_side: outside
  wall_thickness: 0.015625       # the mesh's thinnest wall (sizes the default sdf_cell_size)
fluid:
  # both arms of the L: the arm along x, then the rest of the arm along y
  - box: {min: [-0.125, -0.125, 0.0], max: [0.125, 0.0, 0.0625]}
  - box: {min: [-0.125, 0.0, 0.0], max: [0.0, 0.125, 0.0625]}
particle_spacing: 0.0125         # -> 300 per layer x 5 layers = 1500 particles
rest_density: 1000.0
gas_constant: 50.0
# An artificially high kinematic viscosity (water: 1e-6 m^2/s) for a stable, calm interactive fluid.
viscosity: 0.002
time_step: 0.0005
gravity: [0.0, 0.0, -9.81]
restitution: 0.0
friction: 0.0
