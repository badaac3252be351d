"""The graphs the project ships, in models/policies/: the runtime's default pursuer and the learned evader
that the name `learned` stands for everywhere.

sim/evaders.py builds evaders by name but names no file of the packages above it: it finds the shipped
learned evader through the entry point `learned` of the group "sharkswarm.evader_graphs", which
pyproject.toml points here.
"""

from pathlib import Path

POLICIES = Path(__file__).parent / "policies"
SHIPPED_PURSUER = POLICIES / "pursuer.onnx"  # the shipped pursuer policy, exported (models/export.py)
SHIPPED_EVADER = POLICIES / "evader_ddpg.onnx"  # the shipped learned (DDPG) evader, exported
