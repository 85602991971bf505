# Training data for experiments/learn_warm_start.py, planned as a sweep:
#
#     torchsgfp sweep experiments/sweeps/warm_start_intel.yaml --out runs/sweep_warm_start
#     python -m experiments.learn_warm_start --train-from runs/sweep_warm_start
#
# Raise `count` (and add `--address HEAD:6379`) for a larger training set on a cluster.
name: warm_start_intel
p_safe: 0.45
waypoints: 48
maps: [intel]
robots: [{disc: 0.2}]
queries:
  sample: {count: 512, seed: 0, clearance: 0.1, min_distance: 3.0}
batch: 64
seeds: 1
planners:
  - {name: ours, planner: ours, options: {}}
