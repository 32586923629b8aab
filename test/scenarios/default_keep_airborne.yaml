# Test scenario (test/test_system.py): config/scenarios/default.yaml plus demand.keep_airborne.
name: default_keep_airborne
description: 'The default demo with a closed-loop demand: 8 aircraft kept airborne on top of its streams
  (test of refill flights through every node).'
seed: 1
dt_s: 1.0
duration_s: 300.0
dim: 2
strategy: guidance
energy_model: safadi
airspace:
  rings: 2
  region_radius_m: 250.0
  layers:
  - z_m: 500.0
    z_min_m: 500.0
    z_max_m: 500.0
aircraft:
  safety_radius_m: 50.0
  detection_radius_m: 200.0
  max_speed_mps: 20.0
  control_gain_per_s: 5.0
  arrival_radius_m: 50.0
  waypoint_capture_radius_m: 100.0
guidance:
  planner: fast
  replan_period_s: 60.0
  replan_on_new_flights: true
measurement:
  centre_m:
  - 0.0
  - 0.0
  radius_m: 400.0
metrics:
  window_s: 60.0
demand:
  inflow:
  - name: R13_to_R7
    origin:
      region: 13
      spread_m: 150.0
    destination:
      region: 7
      spread_m: 150.0
    rate_per_s: 0.08
    end_s: 100.0
  - name: R7_to_R13
    origin:
      region: 7
      spread_m: 150.0
    destination:
      region: 13
      spread_m: 150.0
    rate_per_s: 0.08
    end_s: 100.0
  - name: R16_to_R10
    origin:
      region: 16
      spread_m: 150.0
    destination:
      region: 10
      spread_m: 150.0
    rate_per_s: 0.08
    end_s: 100.0
  - name: R10_to_R16
    origin:
      region: 10
      spread_m: 150.0
    destination:
      region: 16
      spread_m: 150.0
    rate_per_s: 0.08
    end_s: 100.0
  keep_airborne:
    aircraft: 8
stop_when_all_arrived: false
