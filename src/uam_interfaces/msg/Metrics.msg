# Live key performance indicators of a run (paper Table 3), cumulative since the start.

std_msgs/Header header                  # stamp = simulation time
uint64 step                             # [-]
uint32 n_scheduled                      # flights not yet departed [-]
uint32 n_active                         # aircraft in the air [-]
uint32 n_arrived                        # completed trips [-]
float64 avg_min_separation_m            # mean over aircraft of their minimum distance to any other [m]
float64 avg_travel_speed_mps            # mean ground speed of active aircraft over the run [m/s]
float64 trip_completion_rate_per_s      # completed trips per second of simulation time [trip/s]
float64 energy_per_trip_kwh             # energy of completed trips divided by their number [kWh/trip]
float64 steps_per_wall_s                # computational efficiency [step/s]
uint32 los_events                       # pair onsets of loss of separation (distance < 2 r_s) [-]
uint32 deadline_misses                  # aircraft-steps integrated with a stale command [-]
float64 min_separation_m                # smallest centre distance seen this step [m] (inf if < 2 aircraft)
uint32 traffic_resends                  # lock-step: traffic messages sent again for a step whose commands were late [-]
# Rejected messages (uam_common.validation), one entry per (node, topic, reason), of every node
# that reports on /diagnostics, cumulative since the start:
string[] rejected_nodes                 # node that rejected the messages
string[] rejected_topics                # topic or service they came on
string[] rejected_reasons               # reason code (uam_common.validation.REASONS)
uint32[] rejected_counts                # how many [-]
uint32 rejected_total                   # sum of rejected_counts [-]
