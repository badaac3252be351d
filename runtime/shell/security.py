"""The pool's secrets: RF keys for the radio link and certificates + ACL for the bus.

    shark-runtime keys init --config pool.toml [--force]     per-robot RF keys (docs/rf-protocol.md)
    shark-runtime secure init --config pool.toml --out DIR   CA, node certificates, ACL (docs/comms.md)

Keys are written only to the key folder (mode 0700, files 0600); nothing here prints,
logs or records a key: output names robot ids and paths only.
"""

from __future__ import annotations

import socket
from pathlib import Path

from sharkswarm.comms.signing import Keyring

from ..config import ConfigError, RuntimeConfig
from ..run.live import HOST_STATE, radio_keys_dir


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
    return Keyring.generate([r.address for r in config.robots]).save(folder)


def bus_nodes(config: RuntimeConfig) -> list[str]:
    """Every node of the pool: the hub, recorder, tracker, radio, supervisor and one agent per robot."""
    from ..nodes.supervisor import agent_node_name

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
