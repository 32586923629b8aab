# The flights the simulator knows that have not arrived yet (departed or still scheduled).
# Published whenever the set changes, latched (reliable, transient local, keep last 1): a late
# subscriber gets the whole current set, never a fragment.
#
# Layout: struct of arrays, like Traffic. Flight i is aircraft_ids[i]; it flies from
# origins[3*i : 3*i+3] to destinations[3*i : 3*i+3] = (x, y, z) and departs at
# departure_times_s[i]. Primitive arrays keep thousands of flights cheap to publish, to
# deserialise and to check in every subscriber (it changes at almost every step of a
# steady demand). Frame: header.frame_id = "airspace", local ENU.

std_msgs/Header header      # stamp = simulation time of publication
uint32[] aircraft_ids       # unique [-]
float64[] origins           # (x, y, z) per flight, flattened, 3 * len(aircraft_ids) [m]
float64[] destinations      # (x, y, z) per flight, flattened [m]
float64[] departure_times_s # simulation time of departure, >= 0 [s]
uint32[] arrived_ids        # aircraft that arrived since the start of the run (cumulative)
