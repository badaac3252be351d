"""The pool's secrets: RF keys for the radio link and certificates + ACL for the bus.

    shark-runtime keys init --config pool.toml [--force]     per-robot RF keys (docs/rf-protocol.md)
    shark-runtime secure init --config pool.toml --out DIR   CA, node certificates, ACL (docs/comms.md)

Keys are written only to the key folder (mode 0700, files 0600); nothing here prints,
logs or records a key: output names robot ids and paths only.
"""

from __future__ import annotations

import socket
from collections import Counter
from pathlib import Path

from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import Keyring, KeyFileError

from .config import ConfigError, RuntimeConfig

HOST_STATE = "host-rf-state.json"  # the host's reserved RF timestamps, next to the keys


def radio_keys_dir(config: RuntimeConfig) -> Path:
    return config.path(config.radio.keys)


def open_radio_link(config: RuntimeConfig) -> SerialLink:
    """The host's signed serial link to the pool's robots, with the keys and state of radio.keys."""
    folder = radio_keys_dir(config)
    try:
        keys = Keyring.load(folder)
    except KeyFileError as err:
        raise ConfigError(f"radio.keys: {err}") from None
    missing = sorted(set(robot_addresses(config)) - set(keys.robot_ids))
    if missing:
        raise ConfigError(f"radio.keys: {folder} has no key for radio address(es) {missing}; "
                          "run `shark-runtime keys init --force` and load the new keys into every robot")
    return SerialLink(config.radio_url(), keys, repeat_period=config.radio.repeat_period,
                      state_path=folder / HOST_STATE)


def robot_addresses(config: RuntimeConfig) -> list[int]:
    return [r.id if r.radio_address is None else r.radio_address for r in config.robots]


def keys_init(config: RuntimeConfig, force: bool = False) -> list[Path]:
    """Fresh RF keys for every robot's radio address into radio.keys; refuses to replace keys without force."""
    folder = radio_keys_dir(config)
    if any(folder.glob("robot-*.key")) and not force:
        raise ConfigError(f"radio.keys: {folder} already holds keys; --force replaces them (every robot "
                          "then needs its new key file)")
    if force:
        for old in folder.glob("robot-*.key"):
            old.unlink()
        (folder / HOST_STATE).unlink(missing_ok=True)  # new keys: no frame signed before can verify
    return Keyring.generate(robot_addresses(config)).save(folder)


def rejections(session) -> dict:
    """What a run refused, by reason: RF frames the host dropped, bus payloads every node dropped (malformed,
    or naming another robot than their key), control events the radio bridge ignored (not from the
    supervisor) and READYs the supervisor ignored (not from the node they name). For summary.json."""
    buses = [session.hub, *(n.bus for n in (session.supervisor, session.radio, session.tracker, *session.agents))]
    if session.recorder is not None:
        buses.append(session.recorder.bus)
    bus = sum((r.dropped for b in buses for r in b.receivers), start=Counter())
    ignored = {k: v for k, v in session.radio.bridge.counts.items() if k.startswith("ignored")}
    ignored.update(session.supervisor.supervisor.ignored)
    return {"rf_frames": dict(session.link.rejected), "bus_messages": dict(bus), "control_events_ignored": ignored}


def bus_nodes(config: RuntimeConfig) -> list[str]:
    """Every node of the pool: the hub, recorder, tracker, radio, supervisor and one agent per robot."""
    from .supervisor import agent_node_name

    return ["runtime", "recorder", "tracker", "radio", "supervisor", *(agent_node_name(r.id) for r in config.robots)]


def secure_init(config: RuntimeConfig, out: str | None = None) -> Path:
    """CA, node certificates and the router's ACL for `config`'s pool (comms/bus_security.py)."""
    from sharkswarm.comms.bus import Keys
    from sharkswarm.comms.bus_security import SecurityError, write_security

    bus = config.bus_config()
    folder = Path(out) if out else Path(bus.security_dir or config.path("bus-security"))
    hosts = sorted({e.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]") for e in bus.listen + bus.connect}
                   - {"0.0.0.0", "::", ""} | {socket.gethostname()})
    try:
        return write_security(folder, Keys.of(bus).root, bus_nodes(config), hosts)
    except SecurityError as err:
        raise ConfigError(str(err)) from None
