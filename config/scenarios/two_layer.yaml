# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: two_layer
description: 'Two-layer network (z = 400 and 600 m, tubes R10-R29 and R16-R35): OD between R10
  and R16 in the lower layer, 0.15/s each way over [0, 1200] s (above one layer''s capacity)'
seed: 1
dt_s: 1.0
duration_s: 1800.0
dim: 3
strategy: guidance
energy_model: safadi
airspace:
  rings: 2
  region_radius_m: 250.0
  layers:
  - {z_m: 400.0}
  - {z_m: 600.0}
  tubes:
  - [10, 29]
  - [16, 35]
aircraft: {safety_radius_m: 50.0, detection_radius_m: 200.0, max_speed_mps: 20.0, control_gain_per_s: 5.0,
  arrival_radius_m: 50.0, waypoint_capture_radius_m: 100.0}
guidance: {planner: fast, replan_period_s: 60.0, replan_on_new_flights: true}
measurement:
  centre_m: [0.0, 0.0]
  radius_m: 400.0
metrics: {window_s: 60.0}
demand:
  inflow:
  - name: R10_to_R16
    origin: {region: 10, spread_m: 200.0, z_m: 400.0}
    destination: {region: 16, spread_m: 200.0, z_m: 400.0}
    rate_per_s: 0.15
    end_s: 1200.0
  - name: R16_to_R10
    origin: {region: 16, spread_m: 200.0, z_m: 400.0}
    destination: {region: 10, spread_m: 200.0, z_m: 400.0}
    rate_per_s: 0.15
    end_s: 1200.0
