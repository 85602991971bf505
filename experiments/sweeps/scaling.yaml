# The scaling study as a sweep: total planning time against the samples drawn, ours against the
# GP planner, from the straight line on the Intel query. `tolerance: 1.0e-9` (metres) switches the
# convergence test off, so every run draws 20 samples x max_iterations; each row's time_s is the whole
# call. (experiments/scaling.py times single updates instead; this is the end-to-end view.)
#
#     torchsgfp sweep experiments/sweeps/scaling.yaml --out runs/sweep_scaling
#     python -m experiments.sweep_summary runs/sweep_scaling
#
# More repetitions on a cluster: raise `seeds` and add `--address HEAD:6379`.
name: scaling
p_safe: 0.45
waypoints: 100
maps: [intel]
robots: [{disc: 0.2}]
queries:
  explicit:
    - {start: [-6.0, 0.3], goal: [10.5, -2.5]}
batch: 1
seeds: 3
planners:
  - name: ours
    planner: ours
    options: {offset: line, tolerance: 1.0e-9}
    grid: {max_iterations: [25, 50, 100, 250, 500, 1000]}
  - name: gp
    planner: gp
    options: {offset: line, tolerance: 1.0e-9, lengthscale: 0.1, noise: 0.01}
    grid: {max_iterations: [25, 50, 100, 200]}
