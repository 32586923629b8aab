# uam-atm reproduction profile for the tests: the whole pipeline in well under a minute.
# Schema: src/uam_experiments/uam_experiments/experiments.py
name: tiny
description: 'Pipeline check, not a result: 2 seeds, every time x 0.04 and at most 60 s per run,
  4 aircraft in the motivating example, planner comparison N = 2..3'
seeds: [1, 2]
time_scale: 0.04
duration_cap_s: 60.0
metrics_window_s: 5.0
heatmap_window_s: 300.0
trajectory_seeds: 1
motivating_count: 4
gap:
  sizes: [2, 3]
  sets_per_size: 2
  enumerate_max_space: 1000.0
  exact_budget_s: 5.0
  picture_size: 3
