# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: city
description: 'City scale: two layers (z = 400 and 600 m) of rings: 22 (1519 regions per layer, about
  247 km2 each), 25 tubes (the centre and the six corners of rings 4, 10, 16, 22); 10 000 aircraft
  depart at t = 0 on trips >= 2.5 km (90 % within a layer, 10 % changing layer), 2 more per second
  keep departing; guidance replans incrementally on new flights and everyone every 60 s'
seed: 1
dt_s: 1.0
duration_s: 120.0
dim: 3
strategy: guidance
energy_model: safadi
record_trajectories: false
airspace:
  rings: 22
  region_radius_m: 250.0
  layers:
  - {z_m: 400.0}
  - {z_m: 600.0}
  tubes:
  - [0, 1519]
  - [37, 1556]
  - [41, 1560]
  - [45, 1564]
  - [49, 1568]
  - [53, 1572]
  - [57, 1576]
  - [271, 1790]
  - [281, 1800]
  - [291, 1810]
  - [301, 1820]
  - [311, 1830]
  - [321, 1840]
  - [721, 2240]
  - [737, 2256]
  - [753, 2272]
  - [769, 2288]
  - [785, 2304]
  - [801, 2320]
  - [1387, 2906]
  - [1409, 2928]
  - [1431, 2950]
  - [1453, 2972]
  - [1475, 2994]
  - [1497, 3016]
aircraft: {safety_radius_m: 50.0, detection_radius_m: 200.0, max_speed_mps: 20.0, control_gain_per_s: 5.0,
  arrival_radius_m: 50.0, waypoint_capture_radius_m: 100.0}
guidance: {planner: fast, replan_period_s: 60.0, replan_on_new_flights: true, replan_scope: incremental}
measurement:
  centre_m: [0.0, 0.0]
  radius_m: 400.0
metrics: {window_s: 60.0}
demand:
  inflow:
  - name: lower
    origin: {regions: all, layer: 0, spread_m: 216.0}
    destination: {regions: all, layer: 0, spread_m: 216.0}
    count: 4500
    departure_s: 0.0
    min_trip_m: 2500.0
  - name: upper
    origin: {regions: all, layer: 1, spread_m: 216.0}
    destination: {regions: all, layer: 1, spread_m: 216.0}
    count: 4500
    departure_s: 0.0
    min_trip_m: 2500.0
  - name: climb
    origin: {regions: all, layer: 0, spread_m: 216.0}
    destination: {regions: all, layer: 1, spread_m: 216.0}
    count: 500
    departure_s: 0.0
    min_trip_m: 2500.0
  - name: descend
    origin: {regions: all, layer: 1, spread_m: 216.0}
    destination: {regions: all, layer: 0, spread_m: 216.0}
    count: 500
    departure_s: 0.0
    min_trip_m: 2500.0
  - name: sustain
    origin: {regions: all, layer: 0, spread_m: 216.0}
    destination: {regions: all, layer: 0, spread_m: 216.0}
    rate_per_s: 2.0
    start_s: 1.0
    min_trip_m: 2500.0
