"""`shark-runtime node KIND`: one node alone on the configured bus, until Ctrl-C or SIGTERM."""

from __future__ import annotations

import signal
import threading

from sharkswarm.comms.bus import Bus
from sharkswarm.vision import open_source

from .agents import EvaderAgent, PursuerAgent, PursuerBatch, load_pursuer_policy
from .config import ConfigError, RuntimeConfig
from .nodes import AgentNode, RadioNode, SupervisorNode, TrackerBusNode
from .radio import RadioBridge
from .security import open_radio_link
from .supervisor import Supervisor
from .team import Team
from .tracking import TrackerNode


def run_node(kind: str, config: RuntimeConfig, robot: int | None = None) -> None:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    policy = load_pursuer_policy(config)
    team = Team.from_config(config, config.pool.dt or policy.card.dt)
    bus_config = config.bus_config()
    if kind == "agent":
        if robot not in team.ids:
            raise ConfigError(f"--robot: give one of the configured robot ids {list(team.ids)}")
        agent = (EvaderAgent(team, config.policy.evader, policy.card.dt) if robot == team.evader_id
                 else PursuerAgent(team, robot, PursuerBatch(team, policy)))
        node = AgentNode.open(bus_config, agent)
    elif kind == "radio":
        if config.radio.port == "mock":
            raise ConfigError("radio.port: a standalone radio node needs a serial port, not the mock radio")
        link = open_radio_link(config).start()
        bus = Bus(bus_config, "radio")
        node = RadioNode(bus, RadioBridge(link, config, team, bus.publish))
    elif kind == "supervisor":
        bus = Bus(bus_config, "supervisor")
        node = SupervisorNode(bus, Supervisor(config, team, bus.publish))
    else:
        if config.is_mock:
            raise ConfigError("camera.source: a standalone tracker needs a camera, not the mock camera")
        node = TrackerBusNode(Bus(bus_config, "tracker"), TrackerNode.from_config(config))
        source = open_source(config.camera_spec())
        threading.Thread(target=lambda: (node.run(source, stop), stop.set()), daemon=True).start()
    print(f"node {kind} on pool {bus_config.pool!r}; Ctrl-C to stop")
    stop.wait()
    if kind == "supervisor":
        node.supervisor.shutdown()
    node.close()
