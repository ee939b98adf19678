# A scene under a gravity schedule, with random samples: the liquid's push on the tilted tank
# against its weight (force_error), its density error and cost, 2 tilts x 4 drawn viscosities.
name: tilted_tank
scene: tank                  # a preset or a scene file
solver: dfsph
duration: 1.5                # simulated seconds
overrides: {particle_spacing: 0.02}
gravity: {tilt_deg: 10, axis: x, ramp: 0.5}      # or [[t, gx, gy, gz], ...], linear between rows
vary:
  gravity.tilt_deg: [5, 15]
  artificial_viscosity: {random: [0.005, 0.05], log: true}
samples: 4                   # joint random draws, crossed with the lists and grids
seed: 1
measure: [force, liquid, density_error, cost]
out: results/tilted_tank
