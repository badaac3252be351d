"""Shared fixtures: a small exported pursuer graph (untrained) when the shipped one is absent."""

import subprocess
import sys
from pathlib import Path

import pytest

from sharkswarm.runtime.nodes.agents import default_policy_path

EXPORT = """
import sys, torch
from sharkswarm.models.export import build_card, export_network
from sharkswarm.models.policy import PolicyConfig, TeamPolicy
from sharkswarm.sim.world import WorldConfig
torch.manual_seed(0)
team = TeamPolicy(PolicyConfig())
export_network(team.nets[0], build_card(team, WorldConfig(), {}, {}), sys.argv[1])
"""


@pytest.fixture(scope="session")
def policy_path(tmp_path_factory) -> Path:
    """The shipped pursuer graph if it exists, else a freshly exported untrained one."""
    if default_policy_path().is_file():
        return default_policy_path()
    path = tmp_path_factory.mktemp("policy") / "pursuer.onnx"
    subprocess.run([sys.executable, "-c", EXPORT, str(path)], check=True)
    return path
