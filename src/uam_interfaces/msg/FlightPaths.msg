# All current paths, published by guidance at every replan. Latched (reliable, transient local,
# keep last 1): each message is a complete snapshot, so a late subscriber needs only the last one.
# An aircraft absent from the snapshot keeps the path it has (initially its direct route); a
# listed one gets its path again from waypoint 1, and its agent skips at once every waypoint
# already behind it (so re-sending an unchanged path does not turn an aircraft back).

std_msgs/Header header      # stamp = simulation time of the replan
uint32 revision             # increases with every replan [-]
uint64 valid_from_step      # first traffic step the sender meant these paths for; informational (agents apply a snapshot on arrival) [-]
string method               # planner method, e.g. "fast", "exhaustive", "direct", or a user's
float64 plan_ms             # wall time of the replan [ms]
float64 cost_s              # estimated total cost of the joint path [s]
uint32 status_version       # the /uam/airspace status_version the plan saw (0 = not given) [-]
FlightPath[] paths
uint32[] failed_ids         # aircraft that could not be planned (keep their previous path)
string[] failure_reasons    # one reason per failed id
