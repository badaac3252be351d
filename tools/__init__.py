"""sharkswarm.tools"""
