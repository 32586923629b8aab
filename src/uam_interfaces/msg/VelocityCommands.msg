# Velocity commands for step `step`, from one avoidance node (one agent or a host of many agents).
#
# Aircraft i is aircraft_ids[i]; its command is velocities[3*i : 3*i+3] = (vx, vy, vz).
# Each agent computes its own command from its own path and the neighbour states it received;
# a host batches the commands of the agents it hosts into one message per step, so per-step
# traffic stays O(N) in size and O(hosts) in message count.
# Frame: header.frame_id = "airspace", ENU.

std_msgs/Header header      # stamp = simulation time of the traffic step these answer
uint64 step                 # the traffic step k these commands are for [-]
string sender               # node name of the agent or host that computed them
uint32[] aircraft_ids       # [-]
float64[] velocities        # commanded velocity per aircraft, flattened (vx, vy, vz) [m/s]
uint32[] excluded_ids       # aircraft the sender could not command (bad state): sim keeps their last command
