"""uam_sim: the simulator core (flights, kinematics, demand, scenario, metrics, batch runner)
and the ROS 2 simulator node.
"""
