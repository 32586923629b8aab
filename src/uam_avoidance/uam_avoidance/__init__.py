"""uam_avoidance package."""
