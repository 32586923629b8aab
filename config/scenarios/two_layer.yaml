# uam-atm scenario. Schema: src/uam_sim/uam_sim/scenario.py; demand profiles: docs/simulator.md.
name: two_layer
description: 'Two-layer network (z = 400 and 600 m, tubes R10-R29 and R16-R35): OD between R10
  and R16, 0.3/s each way over [0, 1200] s as in single_layer_r10_r16, concentrated in the
  lower layer (0.24/s at z = 400 m, 0.06/s between R29 and R35 at z = 600 m); trips counted
  in [300, 1200] s'
seed: 1
dt_s: 1.0
duration_s: 1800.0
dim: 3
strategy: guidance
stop_when_all_arrived: false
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
metrics: {window_s: 60.0, completion_window_s: [300.0, 1200.0]}
demand:
  inflow:
  - name: R10_to_R16
    origin: {region: 10, spread_m: 200.0, z_m: 400.0}
    destination: {region: 16, spread_m: 200.0, z_m: 400.0}
    rate_per_s: 0.24
    end_s: 1200.0
  - name: R16_to_R10
    origin: {region: 16, spread_m: 200.0, z_m: 400.0}
    destination: {region: 10, spread_m: 200.0, z_m: 400.0}
    rate_per_s: 0.24
    end_s: 1200.0
  - name: R29_to_R35
    origin: {region: 29, spread_m: 200.0, z_m: 600.0}
    destination: {region: 35, spread_m: 200.0, z_m: 600.0}
    rate_per_s: 0.06
    end_s: 1200.0
  - name: R35_to_R29
    origin: {region: 35, spread_m: 200.0, z_m: 600.0}
    destination: {region: 29, spread_m: 200.0, z_m: 600.0}
    rate_per_s: 0.06
    end_s: 1200.0
