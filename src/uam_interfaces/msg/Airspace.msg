# The regional airspace network and its current status. Latched (reliable, transient local,
# keep last 1); republished whenever a region's capacity or closure changes.
# Frame: header.frame_id = "airspace", ENU.

std_msgs/Header header
uint32 status_version       # increases with every status change [-]
float64 region_radius_m     # hexagon circumradius R; neighbouring centres sqrt(3) R apart [m]
uint16 rings                # rings of hexagons around the centre region per layer [-]
Layer[] layers
Region[] regions
Tube[] tubes
