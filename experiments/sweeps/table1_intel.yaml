# Table I of the paper as a sweep: the Intel Research Lab query, five methods, five seeds.
#
#     torchsgfp sweep experiments/sweeps/table1_intel.yaml --out runs/sweep_table1_intel
#     python -m experiments.sweep_summary runs/sweep_table1_intel
#
# The options are experiments/common.py's intel_methods(). For 100 seeds on a cluster, set
# `seeds: 100` and add `--address HEAD:6379`: the five seeds already planned are kept.
# (The clearance row of table1_intel.py is not part of a sweep's rows.)
name: table1_intel
p_safe: 0.45
waypoints: 100
maps: [intel]                 # the bundled Intel lab log, as torchsgfp.load_map() trains it
robots: [{disc: 0.2}]
queries:
  explicit:
    - {start: [-6.0, 0.3], goal: [10.5, -2.5]}
batch: 1
seeds: 5
planners:
  - {name: ours_line, planner: ours, options: {offset: line}}
  - {name: ours_offset, planner: ours, options: {offset: auto}}
  - {name: gp_line, planner: gp, options: {lengthscale: 0.1, noise: 0.01, max_iterations: 300, offset: line}}
  - {name: gp_offset, planner: gp, options: {lengthscale: 0.1, noise: 0.01, max_iterations: 300, offset: auto}}
  - {name: rrtstar, planner: rrtstar, options: {max_iterations: 2000, edge_resolution: 0.2}}
