"""The secure profile's part of a ``zenoh.Config``: mutual TLS, access control, size limits.

``apply_secure(conf, cert_dir, identity)`` makes every link of the process ``tls/`` (the only
protocol it opens or accepts), authenticated both ways by the project's authority
(``cert_dir/ca.pem``) with the process's own certificate (``cert_dir/<identity>.pem``, whose
common name is the identity; ``ddteleop certs`` makes them), and adds the same access-control
policy to every process. docs/security.md says what it stops and what it does not.

Zenoh's access control decides each message at each process, per link, by the common name of the
certificate at the other end (``cert_common_names``). Its decision rules (zenoh 1.10,
``zenoh/src/net/routing/interceptor/authorization.rs``, checked by tests/test_security.py): for a
subject, a matching ``deny`` rule wins over any ``allow``; with ``default_permission: "deny"`` a
message passes only if an ``allow`` rule of one of the link's subjects includes its key; a link
matching no subject gets the default. Rules are per message type (``put``, ``delete``,
``declare_subscriber``, ``liveliness_token`` ...) and per flow (``ingress``, ``egress``).

The policy, identical in every process, default deny:

- ingress ``put``/``delete``: ``master`` on ``ddteleop/*/master/**``, ``slave`` on ``slave/**``,
  ``assist`` on ``assist/**``, ``operator`` on ``operator/**``, ``conductor`` on ``launcher/**``,
  ``recorder`` on ``recorder/**`` (its end-of-stream acknowledgements); nobody else, nothing else.
- ingress liveliness tokens: each identity only at ``ddteleop/*/presence/<identity>``.
- ingress subscriber, liveliness-subscriber and liveliness-query declarations: any identity.
- ``router``: everything on ingress (it forwards the others' samples, having checked them itself).
- egress: everything to any identity; nothing to a certificate of another name.

Sizes: ``transport.link.rx.max_message_size`` (the defragmentation buffer) at 64 KiB, and a
``low_pass_filter`` dropping any put or delete on ``ddteleop/**`` whose payload exceeds the wire's
32 KiB (``wire.MAX_PAYLOAD_BYTES``), both ways.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import wire
from .config import ConfigError
from .zenoh_config import MAX_MESSAGE_BYTES  # noqa: F401 - the same limit; re-exported for tests
from .zenoh_config import ROUTER_PROBE_KEY

IDENTITIES = ("router", "master", "slave", "assist", "operator", "recorder", "conductor")
# the services' streams each identity may publish (wire.STREAMS' <service>/ part)
PUBLISHES = {"master": "master", "slave": "slave", "assist": "assist", "operator": "operator",
             "conductor": "launcher", "recorder": "recorder"}
# the services that declare a presence token under their own name
PRESENCE = ("master", "slave", "assist", "operator", "recorder")
ENV_VAR = "DDTELEOP_SECURE"

ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
OBSERVE_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


def cert_paths(cert_dir, identity: str) -> dict[str, Path]:
    """``{"ca", "cert", "key"}`` of ``identity`` in ``cert_dir``; ``ConfigError`` naming what is missing."""
    if identity not in IDENTITIES:
        raise ConfigError("secure.identity", f"{identity!r} is not one of {', '.join(IDENTITIES)}")
    d = Path(cert_dir)
    paths = {"ca": d / "ca.pem", "cert": d / f"{identity}.pem", "key": d / f"{identity}.key"}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        raise ConfigError("secure", f"missing {', '.join(missing)} (make them with: ddteleop certs {d})")
    return {k: p.resolve() for k, p in paths.items()}


def access_control() -> dict:
    """The ``access_control`` section every process of the secure profile carries."""
    prefix = wire.KEY_PREFIX
    rules = [
        {"id": "egress", "messages": list(ALL_MESSAGES), "flows": ["egress"], "permission": "allow",
         "key_exprs": ["**"]},
        {"id": "observe", "messages": list(OBSERVE_MESSAGES), "flows": ["ingress"], "permission": "allow",
         "key_exprs": ["**"]},
        {"id": "forward", "messages": list(ALL_MESSAGES), "flows": ["ingress"], "permission": "allow",
         "key_exprs": ["**"]},
    ]
    # The conductor's question to the router (ZenohBus.watch_router): an admin-space key, which
    # "**" does not match (a chunk that starts with @ is verbatim), so each side allows it by name.
    # In the conductor's process these rules face the router (the query out, the answer in); in the
    # router's they face the conductor (the query in, the answer out).
    for kind in ("query", "reply"):
        rules.append({"id": f"probe_{kind}", "messages": [kind], "flows": ["ingress", "egress"],
                      "permission": "allow", "key_exprs": [ROUTER_PROBE_KEY]})
    policies = [{"id": "router", "rules": ["egress", "forward", "probe_query", "probe_reply"], "subjects": ["router"]}]
    for identity in IDENTITIES[1:]:
        own = ["egress", "observe"]
        if identity in PUBLISHES:
            rules.append({"id": f"put_{identity}", "messages": ["put", "delete"], "flows": ["ingress"],
                          "permission": "allow", "key_exprs": [f"{prefix}/*/{PUBLISHES[identity]}/**"]})
            own.append(f"put_{identity}")
        if identity in PRESENCE:
            rules.append({"id": f"token_{identity}", "messages": ["liveliness_token"], "flows": ["ingress"],
                          "permission": "allow", "key_exprs": [f"{prefix}/*/presence/{identity}"]})
            own.append(f"token_{identity}")
        if identity == "conductor":  # its liveness probe of the router, answered by the router alone
            own += ["probe_query", "probe_reply"]
        policies.append({"id": identity, "rules": own, "subjects": [identity]})
    subjects = [{"id": i, "cert_common_names": [i]} for i in IDENTITIES]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def low_pass_filter() -> list:
    return [{"id": "wire_size", "messages": ["put", "delete"], "flows": ["ingress", "egress"],
             "key_exprs": [f"{wire.KEY_PREFIX}/**"], "size_limit": wire.MAX_PAYLOAD_BYTES}]


def tls_section(cert_dir, identity: str) -> dict:
    p = {k: str(v) for k, v in cert_paths(cert_dir, identity).items()}
    return {"root_ca_certificate": p["ca"], "enable_mtls": True, "verify_name_on_connect": True,
            "listen_private_key": p["key"], "listen_certificate": p["cert"],
            "connect_private_key": p["key"], "connect_certificate": p["cert"]}


def apply_secure(conf, cert_dir, identity: str) -> None:
    """Turn ``conf`` (a ``zenoh.Config``) into the secure profile's for ``identity``; every
    endpoint it has must already be ``tls/`` (``ConfigError`` names the first that is not)."""
    import zenoh

    for section in ("connect/endpoints", "listen/endpoints"):
        endpoints = json.loads(conf.get_json(section))
        if isinstance(endpoints, dict):  # per-mode form: look at every mode's list
            endpoints = [e for v in endpoints.values() for e in (v or [])]
        for e in endpoints or []:
            if not str(e).startswith("tls/"):
                raise ConfigError("secure", f"the secure profile links over tls/ only, got {e!r} in {section}")
    for key, value in (("transport/link/tls", tls_section(cert_dir, identity)),
                       ("transport/link/protocols", ["tls"]),
                       ("transport/link/rx/max_message_size", MAX_MESSAGE_BYTES),  # even if a file raised it
                       ("access_control", access_control()),
                       ("low_pass_filter", low_pass_filter())):
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise ConfigError("secure", f"{key}: {exc}") from None
