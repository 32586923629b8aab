# One altitude layer of the airspace.

float64 z_m                 # reference altitude (region centroids) [m]
float64 z_min_m             # lower edge of the band [m]
float64 z_max_m             # upper edge of the band [m]
