"""sharkswarm.runtime: `shark-runtime`, the pool operator's program: the nodes, the run loop, recording, replay.

Imports: every other package (the top layer, tests/test_architecture.py).
"""
