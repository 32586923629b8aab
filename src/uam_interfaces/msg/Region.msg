# One hexagonal airspace region (a node of the region graph).
# Frame: "airspace", ENU.

int32 id                            # region id (paper numbering: centre 0, ring 1 = 1..6, ...) [-]
uint16 layer                        # layer index, 0 = lowest [-]
geometry_msgs/Point centre          # centroid, z = the layer's reference altitude [m]
float64 critical_accumulation       # N_cr of the speed rule (eq. 3) [aircraft]
float64 max_speed_mps               # V_max of the speed rule [m/s]
bool closed                         # whole region is a no-fly zone
bool[6] closed_subcells             # triangular sub-cell s (between vertex angles 60 s and 60 (s+1) deg) closed
