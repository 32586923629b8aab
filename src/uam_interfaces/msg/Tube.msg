# A vertical tube connecting two regions of different layers (a graph edge across layers).

int32 region_a              # [-]
int32 region_b              # [-]
