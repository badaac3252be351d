"""sharkswarm.vision"""
