"""uam_tools: the uam command line, the launcher and process supervision, the MCAP recorder,
replay and run reports.
"""
