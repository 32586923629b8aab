# A node taking part in a run announces itself: its role, whether it is ready for lock-step, and
# (avoidance hosts) which aircraft it commands. Latched (reliable, transient local, keep last 1
# per publisher) and republished whenever a field changes. The simulator starts step 0 only when
# every participant it expects is ready and matched, and accepts velocity commands for an
# aircraft only from the command senders of the host that owns it
# (aircraft_id % host_count == host_index).

std_msgs/Header header          # stamp = wall time of the announcement
string node                     # fully qualified name of the announcing node
uint8 role                      # ROLE_* below
uint64 incarnation              # random per process start: a restarted participant is a new one
bool ready                      # subscribed, warmed up and matched: lock-step may start
uint32 host_index               # avoidance: owns the aircraft with id % host_count == host_index
uint32 host_count               # avoidance: hosts sharing the fleet; 0 for the other roles
string[] command_senders        # avoidance: fully qualified names of the nodes publishing its commands
uint32 traffic_subscriptions    # /uam/traffic subscriptions this participant holds [-]
uint32 paths_revision           # latest /uam/paths revision it holds (informational) [-]

uint8 ROLE_OTHER = 0
uint8 ROLE_GUIDANCE = 1
uint8 ROLE_AVOIDANCE = 2
uint8 ROLE_RECORDER = 3
