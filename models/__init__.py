"""sharkswarm.models"""
