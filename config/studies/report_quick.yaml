# The runs of `bench report --quick` (small resolutions): a study of bench/sweep.py. A quick
# report asked for a case this file lacks (--case settled_load) takes that case's smallest plain
# runs from report.yaml. Also runs alone:
#     bench sweep config/studies/report_quick.yaml --out results
name: report_quick
measure: [error, metrics, density_error, cost]
runs:
- {case: hydrostatic, solver: muller2003, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: wcsph, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: dfsph, resolution: 10, overrides: {}}
- {case: hydrostatic, solver: pbf, resolution: 10, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 10, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 16, overrides: {}}
- {case: dam_break, solver: muller2003, resolution: 24, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 10, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 16, overrides: {}}
- {case: dam_break, solver: wcsph, resolution: 24, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 10, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 16, overrides: {}}
- {case: dam_break, solver: dfsph, resolution: 24, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 10, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 16, overrides: {}}
- {case: dam_break, solver: pbf, resolution: 24, overrides: {}}
- {case: sloshing, solver: muller2003, resolution: 10, overrides: {}}
- {case: sloshing, solver: wcsph, resolution: 10, overrides: {}}
- {case: sloshing, solver: dfsph, resolution: 10, overrides: {}}
- {case: sloshing, solver: pbf, resolution: 10, overrides: {}}
- {case: cube_to_sphere, solver: muller2003, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: wcsph, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: dfsph, resolution: 8, overrides: {}}
- {case: cube_to_sphere, solver: pbf, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: muller2003, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: wcsph, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: dfsph, resolution: 8, overrides: {}}
- {case: laplace_droplet, solver: pbf, resolution: 8, overrides: {}}
