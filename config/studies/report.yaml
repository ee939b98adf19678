# The runs of `bench report`: a study of bench/sweep.py (`bench report` keeps the runs of the
# cases and solvers asked for). Also runs alone, without the report's table and plots:
#     bench sweep config/studies/report.yaml --out results
name: report
measure: [error, metrics, density_error, cost]
runs:
# The resting tank (particles per depth). wcsph also with the seed's wall rule instead of wall
# particles: dfsph's and pbf's scenes refuse it.
- {case: hydrostatic, solver: muller2003, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: muller2003, resolution: 20, overrides: {}}
- {case: hydrostatic, solver: wcsph, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: wcsph, resolution: 20, overrides: {}}
- {case: hydrostatic, solver: wcsph, resolution: 10, overrides: {boundary: collision}}
- {case: hydrostatic, solver: dfsph, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: dfsph, resolution: 20, overrides: {}}
- {case: hydrostatic, solver: pbf, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: pbf, resolution: 20, overrides: {}}
# Martin & Moyce's dam break (particles per column side a); the adaptive solvers also at
# one resolution with other time-step factors, kernels and artificial viscosity (pbf's is fixed at 0:
# its viscosity is XSPH).
- {case: dam_break, solver: muller2003, resolution: 10, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 16, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 24, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 32, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 48, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 10, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 24, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 32, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 48, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {cfl_factor: 0.1}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {cfl_factor: 0.4}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {kernel: wendland_c2}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {kernel: muller2003}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {artificial_viscosity: 0.03}}
- {case: dam_break, solver: dfsph, resolution: 10, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 24, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 32, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 48, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {cfl_factor: 0.1}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {cfl_factor: 0.4}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {kernel: wendland_c2}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {kernel: muller2003}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {artificial_viscosity: 0.03}}
- {case: dam_break, solver: pbf, resolution: 10, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 24, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 32, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 48, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {cfl_factor: 0.1}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {cfl_factor: 0.4}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {kernel: wendland_c2}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {kernel: muller2003}}
# The sloshing tank's first mode (particles per depth). dfsph also at 30 layers with Wendland C2
# over 3 spacings: at the default 2 spacings the frequency error climbs to a plateau as the tank is
# refined, and a wider support removes it (docs/sloshing_study.md, section 10).
- {case: sloshing, solver: muller2003, resolution: 10, overrides: {}}
- {case: sloshing, solver: muller2003, resolution: 20, overrides: {}}
- {case: sloshing, solver: wcsph, resolution: 10, overrides: {}}
- {case: sloshing, solver: wcsph, resolution: 20, overrides: {}}
- {case: sloshing, solver: wcsph, resolution: 10, overrides: {artificial_viscosity: 0.03}}
- {case: sloshing, solver: dfsph, resolution: 10, overrides: {}}
- {case: sloshing, solver: dfsph, resolution: 20, overrides: {}}
- {case: sloshing, solver: dfsph, resolution: 10, overrides: {artificial_viscosity: 0.03}}
- {case: sloshing, solver: dfsph, resolution: 30, overrides: {kernel: wendland_c2, effective_radius: 0.01}}
- {case: sloshing, solver: pbf, resolution: 10, overrides: {}}
- {case: sloshing, solver: pbf, resolution: 20, overrides: {}}
# The robot-in-the-loop cases (bench/robot_cases.py; particles per depth, per cup radius for the
# spun cylinder), dfsph and pbf only: wcsph's acoustic steps make the 10 s surge and the 5.8 s sway
# an hour each (docs/robot_loop_validation.md).
- {case: settled_load, solver: dfsph, resolution: 10, overrides: {}}
- {case: settled_load, solver: dfsph, resolution: 20, overrides: {}}
- {case: settled_load, solver: pbf, resolution: 10, overrides: {}}
- {case: settled_load, solver: pbf, resolution: 20, overrides: {}}
- {case: spun_cylinder, solver: dfsph, resolution: 10, overrides: {}}
- {case: spun_cylinder, solver: dfsph, resolution: 12, overrides: {}}
- {case: spun_cylinder, solver: pbf, resolution: 10, overrides: {}}
- {case: spun_cylinder, solver: pbf, resolution: 12, overrides: {}}
- {case: swayed_tank, solver: dfsph, resolution: 10, overrides: {}}
- {case: swayed_tank, solver: dfsph, resolution: 20, overrides: {}}
- {case: swayed_tank, solver: pbf, resolution: 10, overrides: {}}
- {case: swayed_tank, solver: pbf, resolution: 20, overrides: {}}
- {case: faltinsen_surge, solver: dfsph, resolution: 15, overrides: {}}
- {case: faltinsen_surge, solver: dfsph, resolution: 20, overrides: {}}
- {case: faltinsen_surge, solver: pbf, resolution: 15, overrides: {}}
- {case: faltinsen_surge, solver: pbf, resolution: 20, overrides: {}}
# The surface tension cases (bench/tension_cases.py; particles per cube side), akinci2013's model:
# a cube of water in zero gravity rounding to a sphere, and the Laplace pressure of two settled
# drops (docs/surface_tension.md).
- {case: cube_to_sphere, solver: muller2003, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: wcsph, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: dfsph, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: dfsph, resolution: 12, overrides: {}}
- {case: cube_to_sphere, solver: pbf, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: muller2003, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: wcsph, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: dfsph, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: dfsph, resolution: 12, overrides: {}}
- {case: laplace_droplet, solver: pbf, resolution: 8, overrides: {}}
