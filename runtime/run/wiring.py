"""How each node is built: from its own config sections and the team, one function per node kind.

`session.Session` builds every node in one process on one hub, `standalone.run_node` one node alone
(a run split across computers); both go through these, so a node is the same however it is deployed.
"""

from __future__ import annotations

import time
from typing import Callable

from sharkswarm.comms.bus import Bus
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.models.onnx_policy import OnnxPolicy

from ..config import RuntimeConfig
from ..nodes.adapters import RadioNode, SupervisorNode
from ..nodes.agents import load_checked_policy
from ..nodes.radio import RadioBridge
from ..nodes.supervisor import Supervisor
from ..nodes.team import Team


def policy_and_team(config: RuntimeConfig) -> tuple[OnnxPolicy, Team]:
    """The pursuer policy (its model card checked against the config) and the team at its control period."""
    policy = load_checked_policy(config)
    return policy, Team.from_config(config, config.pool.dt or policy.card.dt)


def supervisor_node(bus: Bus, config: RuntimeConfig, team: Team,
                    camera_clock: Callable[[], float] = time.monotonic) -> SupervisorNode:
    """The supervisor: the team and [safety]; `camera_clock` times its camera watchdog (the pool's clock)."""
    return SupervisorNode(bus, Supervisor(config.safety, team, bus.publish, camera_clock=camera_clock))


def radio_node(bus: Bus, config: RuntimeConfig, team: Team, link: SerialLink,
               clock: Callable[[], float] = time.monotonic) -> RadioNode:
    """The radio bridge on `link`: the team (its RF addresses), [safety] and radio.telemetry_stale_s;
    `clock` times its rate limit (the wall clock, or the mock pool's simulated one)."""
    return RadioNode(bus, RadioBridge(link, team, config.safety, bus.publish, clock,
                                      telemetry_stale_s=config.radio.telemetry_stale_s))
