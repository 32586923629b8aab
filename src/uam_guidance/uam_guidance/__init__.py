"""uam_guidance package."""
