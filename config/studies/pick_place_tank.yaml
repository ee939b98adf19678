# A scene under a container schedule: the tank moved 0.2 m along x and back by a pick-and-place
# move, its world poses fed through sim_node's container_pose tracker (100 Hz, 0.1 s fit), over
# four peak accelerations: how hard the liquid pushes the container off its weight after each move.
name: pick_place_tank
scene: tank
solver: dfsph
duration: 2.5                # simulated seconds: the move out (from 0.3 s), the rest and the move back
overrides: {particle_spacing: 0.02}
container: {pick_place: 0.2, start: 0.3}   # motion.PoseTrajectory's keys (tilt --pose's arguments)
vary:
  container.peak_acceleration: [1, 2, 4, 8]   # m/s^2
measure: [force, liquid, density_error, cost]
out: results/pick_place_tank
