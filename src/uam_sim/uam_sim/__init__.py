"""uam_sim package."""
