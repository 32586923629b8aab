# Agent state passed on between avoidance hosts when the traffic is split into sectors
# (traffic_split: sectors; docs/distributed.md, "Spatial split").
#
# Host i owns the aircraft in sector i at each traffic step. At step k it publishes one Handover
# (possibly empty) with every agent it held that is no longer in its sector: the aircraft's
# remaining path, which the new owner flies as an agent would after a hand-over. In lock-step a
# host computes step k once the hand-overs of step k from every other host are in.
# Frame: "airspace", ENU.

std_msgs/Header header      # stamp = simulation time of traffic step `step`
uint64 step                 # the traffic step at which these aircraft left the sender's sector [-]
uint32 host_index           # the sending host [-]
uint32 host_count           # hosts (= sectors) of the run [-]
FlightPath[] agents         # per aircraft: waypoints from the one before its target (so the target is waypoint 1), revision = the /uam/paths revision the path came from (0 = its direct route), region_ids all -1
