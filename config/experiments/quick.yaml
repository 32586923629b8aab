# uam-atm reproduction profile (uam reproduce --profile quick). Schema: src/uam_experiments/uam_experiments/experiments.py
name: quick
description: 'Every experiment of paper section 3 in under 15 minutes on 2 cores: 5 seeds; the
  long scenarios (ramps, near-critical, two-layer, no-fly zones) with every time halved (same
  peak rates, reached twice as fast); planner comparison N = 2..10, 8 OD sets per size'
seeds: [1, 2, 3, 4, 5]
time_scale: 0.5
metrics_window_s: 60.0
heatmap_window_s: 300.0
trajectory_seeds: 1
motivating_count: 20
gap:
  sizes: [2, 3, 4, 5, 6, 7, 8, 9, 10]
  sets_per_size: 8
  enumerate_max_space: 2000000.0
  exact_budget_s: 60.0
  picture_size: 10
