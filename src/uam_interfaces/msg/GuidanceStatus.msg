# Guidance's acknowledgement of one traffic step, used for lock-step synchronisation: the
# avoidance agents computing step `step` wait until guidance has handled it, and until they hold
# paths of revision >= `revision` and the airspace of status version >= `status_version` (closed
# regions are hard limits for the agents), so a replan at step k applies to step k's commands
# exactly as in the in-process batch runner. A guidance node that does not publish
# /uam/airspace sends status_version 0: the agents then keep the airspace of their parameters
# and wait for no airspace message. Publish the same message again when a traffic step comes
# again (the agents refuse a second, different acknowledgement of a step). A guidance node that
# does not publish this at all is still usable: start avoidance with guidance_sync:=false.

std_msgs/Header header      # stamp = simulation time of the step
uint64 step                 # traffic step handled [-]
uint32 revision             # latest paths revision published so far [-]
uint32 status_version       # airspace status version after handling the step (see Airspace); 0 without /uam/airspace [-]
bool replanned              # whether this step triggered a replan
