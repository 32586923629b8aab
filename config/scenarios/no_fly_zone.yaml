# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: no_fly_zone
description: 'Dynamic no-fly zone (paper 3.2.3): regions R0, R1 and R4 closed during [2400,
  3000] s; OD uniform over the other 16 regions (150 m around their centroids) at 0.12/s over
  [0, 3300] s'
seed: 1
dt_s: 1.0
duration_s: 3600.0
dim: 2
strategy: guidance
energy_model: safadi
airspace:
  rings: 2
  region_radius_m: 250.0
  layers:
  - {z_m: 500.0, z_min_m: 500.0, z_max_m: 500.0}
aircraft: {safety_radius_m: 50.0, detection_radius_m: 200.0, max_speed_mps: 20.0, control_gain_per_s: 5.0,
  arrival_radius_m: 50.0, waypoint_capture_radius_m: 100.0}
# allow_closed_origin: aircraft caught inside a region when it closes are replanned out of it
# (the shortest way), instead of failing and keeping their old path through the closed zone.
guidance: {planner: fast, replan_period_s: 60.0, replan_on_new_flights: true,
  planner_params: {allow_closed_origin: true}}
measurement:
  centre_m: [0.0, 0.0]
  radius_m: 400.0
metrics: {window_s: 60.0}
demand:
  inflow:
  - name: uniform
    origin:
      regions: [2, 3, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18]
      spread_m: 150.0
    destination:
      regions: [2, 3, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18]
      spread_m: 150.0
    rate_per_s: 0.12
    end_s: 3300.0
    min_trip_m: 800.0
closures:
- regions: [0, 1, 4]
  start_s: 2400.0
  end_s: 3000.0
