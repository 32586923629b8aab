# Every active aircraft's state at one simulation step, published once per step by the simulator.
#
# Layout: struct of arrays. Aircraft i is aircraft_ids[i]; its position is
# positions[3*i : 3*i+3] = (x, y, z) and its velocity velocities[3*i : 3*i+3] = (vx, vy, vz).
# Primitive arrays (not an array of nested messages) keep 1000 aircraft cheap to serialise
# in rclpy: see bench `interfaces-serialize` and the README's "Message layout".
# Frame: header.frame_id = "airspace", local ENU (x east, y north, z up).

std_msgs/Header header      # stamp = simulation time of this step (sim clock)
uint64 step                 # step number k; time = k * dt_s [-]
float64 dt_s                # simulation time step [s]
uint32[] aircraft_ids       # ids of the active aircraft, ascending [-]
float64[] positions         # (x, y, z) per aircraft, flattened, 3 * len(aircraft_ids) [m]
float64[] velocities        # (vx, vy, vz) per aircraft, flattened [m/s]
int32[] region_ids          # region each aircraft is in; REGION_OUTSIDE if outside the airspace [-]
uint32[] arrived_ids        # aircraft that arrived during the previous step (left the traffic) [-]
float64[] arrived_positions # their positions on arrival, flattened (x, y, z) [m]

int32 REGION_OUTSIDE = -1   # the aircraft is outside every region (horizontally or vertically)
