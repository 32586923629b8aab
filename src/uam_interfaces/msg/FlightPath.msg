# The path one aircraft must follow: waypoints through the pass-by regions. Used by Handover
# (FlightPaths carries many paths as flat arrays in the same layout).
#
# waypoints[3*j : 3*j+3] = (x, y, z) of waypoint j: first the origin (or the aircraft's position
# when it was replanned), then one waypoint per pass-by region (its centroid, or a sub-cell
# centroid when part of the region is closed), then the destination. Another guidance may give
# any intermediate waypoints, with region id -1 for a waypoint that stands for no region: the
# agents fly the coordinates and read no region id. In 3D the z of the target waypoint picks the
# layer whose band the agent flies in; in 2D aircraft keep their departure altitude.
# Frame: "airspace", ENU.

uint32 aircraft_id          # [-]
uint32 revision             # the FlightPaths revision this path came from (0 = the direct route) [-]
int32[] region_ids          # pass-by region ids, one per intermediate waypoint; -1 = none [-]
float64[] waypoints         # flattened (x, y, z), 3 * (len(region_ids) + 2) values [m]
