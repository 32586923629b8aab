"""uam_experiments: the paper's experiments, figures and reproduction report (no ROS)."""
