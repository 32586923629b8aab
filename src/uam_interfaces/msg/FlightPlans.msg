# The flights the simulator knows that have not arrived yet (departed or still scheduled).
# Published whenever the set changes, latched (reliable, transient local, keep last 1): a late
# subscriber gets the whole current set, never a fragment.

std_msgs/Header header      # stamp = simulation time of publication
FlightPlan[] plans
uint32[] arrived_ids        # aircraft that arrived since the start of the run (cumulative)
