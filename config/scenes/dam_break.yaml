# Martin & Moyce (1952) dam break, square column a = 2.25 in = 0.05715 m (see the shared reference
# files martin_moyce_1952_n2_1_square.csv, surge front Z = x/a against T = t sqrt(g/a), and
# martin_moyce_1952_n2_1_square_height.csv, residual column height H = h/a against tau).
# The experiment is effectively 2D: a long narrow tank 4 particle spacings wide, the column spanning
# its whole width, standing against the x = -3a wall. Spacing a/16 = 0.003571875 m.
name: dam_break
container:
  shape: box
  size: [0.3429, 0.0142875, 0.1143]   # [6a, 4 spacings, 2a]
  wall_thickness: 0.00714375          # 2 spacings
fluid:
  - box: {min: [-0.17145, -0.00714375, 0.0], max: [-0.1143, 0.00714375, 0.05715]}   # x in [-3a, -2a], height a
particle_spacing: 0.003571875         # a / 16 -> 16 x 4 x 16 = 1024 particles
rest_density: 1000.0
# sound speed sqrt(C) = 11 m/s, about 10 x the largest surge speed sqrt(2 g a) = 1.06 m/s
gas_constant: 120.0
viscosity: 0.0005
time_step: 0.0002
gravity: [0.0, 0.0, -9.81]
restitution: 0.0                      # no bounce
friction: 0.0                         # free slip
