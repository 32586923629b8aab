# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: plus_2d_near_critical
description: '"+" 2D at a fixed demand at the critical flow (Table 3): four streams, each a quarter
  of the fitted critical outflow G(N_cr) of the "+" 2D baseline MFD, over [0, 1500] s; trips
  counted in [300, 1500] s'
# `uam reproduce` replaces every rate_per_s below by its own fit (uam_experiments/derived.py) of
# the same profile's plus_2d baseline runs; the rate here is what a stand-alone run gets: the
# quick profile's fit (G(N_cr) = 0.405 aircraft/s, 2026-12-15), a quarter per stream.
seed: 1
dt_s: 1.0
duration_s: 1800.0
dim: 2
strategy: guidance
stop_when_all_arrived: false
energy_model: safadi
airspace:
  rings: 2
  region_radius_m: 250.0
  layers:
  - {z_m: 500.0, z_min_m: 500.0, z_max_m: 500.0}
aircraft: {safety_radius_m: 50.0, detection_radius_m: 200.0, max_speed_mps: 20.0, control_gain_per_s: 5.0,
  arrival_radius_m: 50.0, waypoint_capture_radius_m: 100.0}
guidance: {planner: fast, replan_period_s: 60.0, replan_on_new_flights: true}
measurement:
  centre_m: [0.0, 0.0]
  radius_m: 400.0
metrics: {window_s: 60.0, completion_window_s: [300.0, 1500.0]}
demand:
  inflow:
  - name: R13_to_R7
    origin: {region: 13, spread_m: 150.0}
    destination: {region: 7, spread_m: 150.0}
    rate_per_s: 0.1012
    end_s: 1500.0
  - name: R7_to_R13
    origin: {region: 7, spread_m: 150.0}
    destination: {region: 13, spread_m: 150.0}
    rate_per_s: 0.1012
    end_s: 1500.0
  - name: R16_to_R10
    origin: {region: 16, spread_m: 150.0}
    destination: {region: 10, spread_m: 150.0}
    rate_per_s: 0.1012
    end_s: 1500.0
  - name: R10_to_R16
    origin: {region: 10, spread_m: 150.0}
    destination: {region: 16, spread_m: 150.0}
    rate_per_s: 0.1012
    end_s: 1500.0
