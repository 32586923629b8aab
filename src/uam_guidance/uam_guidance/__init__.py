"""uam_guidance: centralized route guidance (the paper's Alg. 1-4) and its ROS 2 node."""
