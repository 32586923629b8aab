# uam-atm reproduction profile (uam reproduce --profile full). Schema: src/uam_experiments/uam_experiments/experiments.py
name: full
description: 'Every experiment of paper section 3 at the scenario files'' own durations, 8 seeds;
  planner comparison N = 2..10, 20 OD sets per size'
seeds: [1, 2, 3, 4, 5, 6, 7, 8]
time_scale: 1.0
metrics_window_s: 60.0
heatmap_window_s: 300.0
trajectory_seeds: 1
motivating_count: 20
gap:
  sizes: [2, 3, 4, 5, 6, 7, 8, 9, 10]
  sets_per_size: 20
  enumerate_max_space: 20000000.0
  exact_budget_s: 300.0
  picture_size: 10
