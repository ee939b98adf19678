# A validation case swept over two keys: the resting tank's bottom-pressure error against
# resolution and artificial viscosity, dfsph (6 runs, about a minute on 2 cores).
#     bench sweep config/studies/hydrostatic_viscosity.yaml            # LocalCluster, one worker per core
#     bench sweep config/studies/hydrostatic_viscosity.yaml --scheduler tcp://10.0.0.5:8786
name: hydrostatic_viscosity
case: hydrostatic            # a validation case: hydrostatic, dam_break, sloshing, settled_load, ...
solver: dfsph
resolution: 10               # particles per depth (varied below)
options: {duration: 0.8}     # the case function's own arguments
vary:
  resolution: [8, 12]
  artificial_viscosity: {grid: [0.0, 0.04, 3]}    # start, stop, count
measure: [error, metrics, density_error, cost]
out: results/hydrostatic_viscosity
