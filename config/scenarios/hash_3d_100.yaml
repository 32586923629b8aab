# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: hash_3d_100
description: '"#": two oblique corridors at 60 degrees, SW-NE (R15-R9) and SE-NW (R17-R11),
  crossing over R0; z in [450, 550] m; ramped inflow per stream 0 -> 0.24/s over [0, 1200] s,
  held to 1500 s, down to 0 at 2100 s (total plateau 0.96/s, about 3x the critical inflow)'
seed: 1
dt_s: 1.0
duration_s: 2700.0
dim: 3
strategy: guidance
energy_model: safadi
airspace:
  rings: 2
  region_radius_m: 250.0
  layers:
  - {z_m: 500.0, z_min_m: 450.0, z_max_m: 550.0}
aircraft: {safety_radius_m: 50.0, detection_radius_m: 200.0, max_speed_mps: 20.0, control_gain_per_s: 5.0,
  arrival_radius_m: 50.0, waypoint_capture_radius_m: 100.0}
guidance: {planner: fast, replan_period_s: 60.0, replan_on_new_flights: true}
measurement:
  centre_m: [0.0, 0.0]
  radius_m: 400.0
metrics: {window_s: 60.0}
demand:
  inflow:
  - name: R15_to_R9
    origin: {region: 15, spread_m: 150.0}
    destination: {region: 9, spread_m: 150.0}
    profile:
    - [0.0, 0.0]
    - [1200.0, 0.24]
    - [1500.0, 0.24]
    - [2100.0, 0.0]
  - name: R9_to_R15
    origin: {region: 9, spread_m: 150.0}
    destination: {region: 15, spread_m: 150.0}
    profile:
    - [0.0, 0.0]
    - [1200.0, 0.24]
    - [1500.0, 0.24]
    - [2100.0, 0.0]
  - name: R17_to_R11
    origin: {region: 17, spread_m: 150.0}
    destination: {region: 11, spread_m: 150.0}
    profile:
    - [0.0, 0.0]
    - [1200.0, 0.24]
    - [1500.0, 0.24]
    - [2100.0, 0.0]
  - name: R11_to_R17
    origin: {region: 11, spread_m: 150.0}
    destination: {region: 17, spread_m: 150.0}
    profile:
    - [0.0, 0.0]
    - [1200.0, 0.24]
    - [1500.0, 0.24]
    - [2100.0, 0.0]
