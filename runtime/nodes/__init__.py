"""The runtime's nodes: each node's logic, with no bus (tracking, agents, radio, supervisor), the episode
events, the team description, and the bus adapters that put each on its own session (adapters).

Imports: runtime.config and every lower package; no other runtime sub-package.
"""
