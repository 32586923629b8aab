# All current paths, published by guidance at every replan. Latched (reliable, transient local,
# keep last 1): each message is a complete snapshot, so a late subscriber needs only the last one.
# An aircraft absent from the snapshot keeps the path it has (initially its direct route); a
# listed one gets its path again from waypoint 1, and its agent skips at once every waypoint
# already behind it (so re-sending an unchanged path does not turn an aircraft back).
#
# Layout: struct of arrays, like Traffic and FlightPlans (a replan of 10 000 aircraft is one
# message that every avoidance host takes whole). Path i belongs to aircraft_ids[i] and has
# m_i = waypoint_counts[i] >= 2 waypoints, the rows of the paths following each other in
# waypoints (x, y, z per waypoint, 3 * sum(m_i) values) and their m_i - 2 pass-by region ids
# following each other in region_ids (sum(m_i - 2) values). A path's waypoints: first the
# origin (or the aircraft's position when it was replanned), then one per pass-by region (its
# centroid, or a sub-cell centroid when part of the region is closed), then the destination.
# Another guidance may give any intermediate waypoints, with region id -1 for a waypoint that
# stands for no region: the agents fly the coordinates and read no region id. In 3D the z of
# the target waypoint picks the layer whose band the agent flies in; in 2D aircraft keep their
# departure altitude. Frame: header.frame_id = "airspace", local ENU.

std_msgs/Header header      # stamp = simulation time of the replan
uint32 revision             # increases with every replan; every path listed is of this revision [-]
uint64 valid_from_step      # first traffic step the sender meant these paths for; informational (agents apply a snapshot on arrival) [-]
string method               # planner method, e.g. "fast", "exhaustive", "direct", or a user's
float64 plan_ms             # wall time of the replan [ms]
float64 cost_s              # estimated total cost of the joint path [s]
uint32 status_version       # the /uam/airspace status_version the plan saw (0 = not given) [-]
uint32[] aircraft_ids       # one per path, unique [-]
uint32[] waypoint_counts    # waypoints of each path, >= 2 [-]
float64[] waypoints         # every path's waypoints, flattened (x, y, z), 3 * sum(waypoint_counts) [m]
int32[] region_ids          # every path's pass-by region ids, sum(waypoint_counts - 2); -1 = none [-]
uint32[] failed_ids         # aircraft that could not be planned (keep their previous path)
string[] failure_reasons    # one reason per failed id
