"""sharkswarm.calibration"""
