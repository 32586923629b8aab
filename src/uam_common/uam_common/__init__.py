"""uam_common: what every uam-atm node shares - airspace geometry, topic contract, message
conversions and ROS parameter helpers.
"""
