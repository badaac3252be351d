"""sharkswarm.comms"""
