"""sharkswarm.runtime"""
