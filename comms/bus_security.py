"""The secured bus: a private CA, one certificate per node, and the router's access control.

`write_security(folder, keys, nodes, hosts)` makes what `BusConfig(secure=True, security_dir=…)`
loads (docs/comms.md, "Securing the bus"):

    ca.pem                the pool's CA certificate (its key, ca.key, signs the nodes' certificates)
    <node>.pem, .key      each node's certificate (CN = the node name; serverAuth + clientAuth)
    acl.json              Zenoh access control for the router: default deny; per node the keys it may put

Certificates are EC P-256, made with the `openssl` command line. The ACL names subjects by
certificate common name, which Zenoh takes from the mutually authenticated TLS link, so a
node can publish only under the keys of its own name:

    tracker              tracks
    agent-<i>            robots/<i>/command
    radio                robots/*/telemetry
    <any node>           events/<its name>    (E-stop/START/STOP count only from events/supervisor)
    every certified node subscribes to everything and declares its own liveliness token.
"""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

CA_DAYS = 3650
NODE_DAYS = 825
ACL_FILE = "acl.json"
READ_MESSAGES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "reply"]


class SecurityError(ValueError):
    """The bus security material is missing or cannot be made."""


def publish_rights(root: str, node: str) -> list[str]:
    """The key expressions `node` may put on (see the module docstring)."""
    keys = [f"{root}/events/{node}"]
    if node == "tracker":
        keys.append(f"{root}/tracks")
    elif node == "radio":
        keys.append(f"{root}/robots/*/telemetry")
    elif node.startswith("agent-") and node[len("agent-"):].isdigit():
        keys.append(f"{root}/robots/{int(node[len('agent-'):])}/command")
    return keys


def access_control(root: str, nodes: list[str]) -> dict:
    """Zenoh 1.x `access_control` for the router: default deny, rights per certificate common name."""
    rules = [
        {"id": "read", "permission": "allow", "flows": ["ingress", "egress"], "messages": READ_MESSAGES,
         "key_exprs": [f"{root}/**"]},
        {"id": "deliver", "permission": "allow", "flows": ["egress"], "messages": ["put", "liveliness_token"],
         "key_exprs": [f"{root}/**"]},
    ]
    policies = [{"rules": ["read", "deliver"], "subjects": list(nodes)}]
    for node in nodes:
        rules.append({"id": f"put {node}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": publish_rights(root, node)})
        rules.append({"id": f"token {node}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["liveliness_token"], "key_exprs": [f"{root}/nodes/{node}"]})
        policies.append({"rules": [f"put {node}", f"token {node}"], "subjects": [node]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": n, "cert_common_names": [n]} for n in nodes], "policies": policies}


def write_security(folder: str | os.PathLike, root: str, nodes: list[str], hosts: list[str]) -> Path:
    """CA, node certificates and acl.json into `folder` (keys mode 0600). `hosts`: the names and IPs
    the router is reached at (its certificate's subjectAltName; loopback is always included)."""
    if shutil.which("openssl") is None:
        raise SecurityError("the openssl command is needed to make the bus certificates")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(folder, 0o700)
    if not (folder / "ca.pem").exists():
        _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                 "-keyout", folder / "ca.key", "-out", folder / "ca.pem", "-days", CA_DAYS,
                 "-subj", "/CN=sharkswarm pool CA", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    names = sorted({"localhost", "127.0.0.1", *hosts})
    san = ",".join(("IP:" if _is_ip(h) else "DNS:") + h for h in names)
    with tempfile.TemporaryDirectory() as tmp:
        ext = Path(tmp) / "ext.cnf"
        ext.write_text("basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                       f"extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName={san}\n")
        for node in nodes:
            csr = Path(tmp) / f"{node}.csr"
            _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                     "-keyout", folder / f"{node}.key", "-out", csr, "-subj", f"/CN={node}")
            _openssl("x509", "-req", "-in", csr, "-CA", folder / "ca.pem", "-CAkey", folder / "ca.key",
                     "-CAcreateserial", "-out", folder / f"{node}.pem", "-days", NODE_DAYS, "-extfile", ext)
    for key in folder.glob("*.key"):
        os.chmod(key, 0o600)
    (folder / ACL_FILE).write_text(json.dumps(access_control(root, nodes), indent=1) + "\n")
    return folder


def tls_config(folder: str | os.PathLike, node: str) -> dict:
    """Zenoh `transport/link/tls` for `node`: the pool CA, its certificate for both directions, mTLS."""
    folder = Path(folder)
    files = {"ca": folder / "ca.pem", "cert": folder / f"{node}.pem", "key": folder / f"{node}.key"}
    missing = [str(p) for p in files.values() if not p.exists()]
    if missing:
        raise SecurityError(f"secured bus: missing {missing}; run `shark-runtime secure init` "
                            f"(node {node!r} needs its certificate)")
    return {"root_ca_certificate": str(files["ca"]), "enable_mtls": True, "verify_name_on_connect": True,
            "listen_certificate": str(files["cert"]), "listen_private_key": str(files["key"]),
            "connect_certificate": str(files["cert"]), "connect_private_key": str(files["key"])}


def load_access_control(folder: str | os.PathLike) -> dict:
    path = Path(folder) / ACL_FILE
    if not path.exists():
        raise SecurityError(f"secured bus: {path} missing; run `shark-runtime secure init`")
    return json.loads(path.read_text())


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def _openssl(*args) -> None:
    out = subprocess.run(["openssl", *map(str, args)], capture_output=True, text=True, timeout=60)
    if out.returncode != 0:
        raise SecurityError(f"openssl {args[0]} failed: {out.stderr.strip()[-300:]}")
