# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: uniform_od_20
description: 'Motivating example (paper Fig. 1a): 20 aircraft with origins and destinations
  uniform over the layer, all departing at t = 0, ORCA only'
seed: 1
dt_s: 1.0
duration_s: 600.0
dim: 2
strategy: baseline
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
metrics: {window_s: 60.0}
demand:
  inflow:
  - name: uniform
    origin: {regions: all, spread_m: 216.0}
    destination: {regions: all, spread_m: 216.0}
    count: 20
    departure_s: 0.0
    min_trip_m: 1000.0
