# One flight: who flies from where to where, and when it departs.
# Frame: "airspace", ENU.

uint32 aircraft_id                      # [-]
geometry_msgs/Point origin              # [m]
geometry_msgs/Point destination         # [m]
builtin_interfaces/Time departure_time  # simulation time of departure [s, ns]
