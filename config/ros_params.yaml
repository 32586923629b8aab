# Parameters of the uam-atm nodes for `ros2 run ... --ros-args --params-file config/ros_params.yaml`
# (values of config/scenarios/default.yaml). `uam run` writes the same file for each run, derived
# from its scenario, into the run directory: the scenario is the one source of truth.
/uam/guidance:
  ros__parameters:
    use_sim_time: true
    planner: fast
    replan_period_s: 60.0
    replan_on_new_flights: true
    replan_scope: all
    affected_by_new_flights: false
    keep_tube_commitments: true
    prefetch_lead_s: 10.0
    asynchronous_replans: false
    aircraft_max_speed_mps: 20.0
    airspace.rings: 2
    airspace.region_radius_m: 250.0
    airspace.layer_z_m:
    - 500.0
    airspace.layer_z_min_m:
    - 500.0
    airspace.layer_z_max_m:
    - 500.0
    airspace.tubes:
    - -1
    - -1
    airspace.critical_accumulation: -1.0
    airspace.max_speed_mps: 20.0
/uam/sim:
  ros__parameters:
    scenario: config/scenarios/default.yaml
    mode: lockstep
    rate: 1.0
    command_deadline_s: 10.0
    host_count: 1
    expect_guidance: true
    expect_recorder: false
    plan_lookahead_s: 30.0
    closures_via_service: false
    output_dir: runs/ros2-run
    strategy: guidance
/recorder:
  ros__parameters:
    use_sim_time: false
/avoidance_host:
  ros__parameters:
    use_sim_time: true
    dim: 2
    host_count: 1
    agents_per_node: 0
    guidance_sync: true
    expect_paths: true
    expect_recorder: false
    waypoint_capture_radius_m: 100.0
    arrival_radius_m: 50.0
    control_gain_per_s: 5.0
    orca.safety_radius_m: 50.0
    orca.detection_radius_m: 200.0
    orca.max_speed_mps: 20.0
    orca.time_horizon_s: 5.0
    orca.max_neighbors: 32
    orca.time_step_s: 1.0
    orca.symmetry_breaking_rad: 0.05
    orca.goal_tie_break: false
    orca.altitude_band: true
    orca.geofence: true
    airspace.rings: 2
    airspace.region_radius_m: 250.0
    airspace.layer_z_m:
    - 500.0
    airspace.layer_z_min_m:
    - 500.0
    airspace.layer_z_max_m:
    - 500.0
    airspace.tubes:
    - -1
    - -1
    airspace.critical_accumulation: -1.0
    airspace.max_speed_mps: 20.0
    host_index: 0
