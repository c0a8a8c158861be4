"""Building the ``zenoh.Config`` of a process: mode, endpoints, an optional JSON5 file.

Precedence: a JSON5/YAML file (``--zenoh-config FILE``, else the ``ZENOH_CONFIG`` environment
variable) is the base; explicit ``mode``/``connect``/``listen`` override it; whatever neither sets
gets our defaults: mode ``client``, a client connects to ``tcp/127.0.0.1:7447``, a router listens
there, a peer listens on ``tcp/127.0.0.1:0``. Loopback by default: nothing listens on every
interface unless asked to.

Zenoh's own threads: unless ``ZENOH_RUNTIME`` is set, ``open_session`` sets it to
``RUNTIME_DEFAULT`` before the process's first session (Zenoh reads it once, then): the receive,
accept and network work handed over to the one application thread, one transmit thread. Zenoh's
default (two receive threads and a hand-over between runtimes for every sample) cost 0.17 of a
core to receive 3 x 1 kHz streams in one subscriber process, this 0.13, and lowered the bare
ping-pong one-way p50 from 163 to 113 us (docs/runtime.md). ``ZENOH_RUNTIME='()'`` gives Zenoh's defaults.

``ZenohSettings.secure`` (a certificate directory) with ``identity`` adds the secure profile
(``zenoh_secure``: mutual TLS, access control, size limits); the defaults are then ``tls/`` on the
same addresses, and every endpoint must be ``tls/``.

A received Zenoh message is limited to ``MAX_MESSAGE_BYTES`` (64 KiB; Zenoh's default is 1 GiB)
unless a file sets another limit, so an oversize sample is dropped before it is reassembled. A put
waits at most ``BLOCK_MAX_US`` (0.3 s; Zenoh's default is 5 s) for a receiver that takes nothing,
then Zenoh closes the link to it, so a stopped receiver cannot freeze a control loop for longer.

Multicast scouting is **always off**, even if the file turns it on: every process is told where
the router is, so discovery on the LAN would only let strangers' sessions (another trial, another
lab machine) join ours. To reach other hosts, give their endpoints with ``--connect``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import zenoh

from .config import ConfigError, require_choice

# every router's admin-space root, which ours open read-only: the conductor's question to the router
# (ZenohBus.watch_router; in the secure profile only the conductor may ask it)
ROUTER_PROBE_KEY = "@/*/router"
MODES = ("client", "peer", "router")
DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"
SECURE_ROUTER_ENDPOINT = "tls/127.0.0.1:7447"
SECURE_PEER_LISTEN = "tls/127.0.0.1:0"
ENV_VAR = "ZENOH_CONFIG"
RUNTIME_ENV_VAR = "ZENOH_RUNTIME"
# Zenoh's rx defragmentation limit (its default is 1 GiB): a message above it is dropped by Zenoh,
# before any of it reaches Python; well above the wire's 32 KiB payload limit (wire.MAX_PAYLOAD_BYTES)
MAX_MESSAGE_BYTES = 64 * 1024
ZENOH_DEFAULT_MAX_MESSAGE_BYTES = 1 << 30
# How long a blocking put may wait for a receiver that takes nothing (its socket's buffers and the
# link's queue full) before Zenoh closes that link. Zenoh's default, 5 s, let a stopped recorder
# freeze the master's and the slave's loops: every receiver of a sample shares its publisher's fate
# (eclipse-zenoh/zenoh#2585). The buffers hold seconds of a trial's traffic first, so a receiver
# that is merely behind (its Zenoh threads still read) never gets here; one cut off loses samples,
# which the recording's accounting reports.
BLOCK_MAX_US = 300_000
ZENOH_DEFAULT_BLOCK_MAX_US = 5_000_000
_BLOCK_KEY = "transport/link/tx/queue/congestion_control/block/wait_before_close"
RUNTIME_DEFAULT = "(rx: (handover: app), acc: (handover: app), net: (handover: app), app: (worker_threads: 1), tx: (worker_threads: 1))"


def use_runtime_default(env=None) -> str:
    """``ZENOH_RUNTIME`` as this process will open Zenoh with: the user's if set, else ours (set now).
    Only the first session of a process reads it."""
    env = os.environ if env is None else env
    return env.setdefault(RUNTIME_ENV_VAR, RUNTIME_DEFAULT)


@dataclass(frozen=True)
class ZenohSettings:
    """What a process's command line says about Zenoh; ``None``/empty means "file or default"."""
    mode: str | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    secure: str | None = None  # the secure profile's certificate directory (zenoh_secure), or None: plain
    identity: str | None = None  # whose certificate, under ``secure``

    def __post_init__(self):
        if self.mode is not None:
            require_choice("zenoh.mode", self.mode, MODES)
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if isinstance(value, str) or not all(isinstance(e, str) for e in value):
                raise ConfigError(f"zenoh.{name}", f"must be a list of endpoints, got {value!r}")
            object.__setattr__(self, name, tuple(value))
            for endpoint in value:
                check_endpoint(f"zenoh.{name}", endpoint)
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ConfigError("zenoh.config_file", f"file not found: {self.config_file}")
        if self.secure is not None and self.identity is None:
            raise ConfigError("secure", "the secure profile needs the process's identity")


def check_endpoint(parameter: str, endpoint: str) -> str:
    """``<protocol>/<address>``, e.g. ``tcp/127.0.0.1:7447``."""
    proto, sep, address = endpoint.partition("/")
    if not sep or not proto or not address:
        raise ConfigError(parameter, f"an endpoint looks like tcp/127.0.0.1:7447, got {endpoint!r}")
    return endpoint


def build_config(settings: ZenohSettings, env=None) -> zenoh.Config:
    """The ``zenoh.Config`` for ``settings`` (see the module docstring for the precedence)."""
    env = os.environ if env is None else env
    path = settings.config_file or env.get(ENV_VAR) or None
    if path:
        if not Path(path).is_file():
            raise ConfigError("zenoh.config_file", f"file not found: {path}")
        try:
            conf = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise ConfigError("zenoh.config_file", f"{path}: {exc}") from None
    else:
        conf = zenoh.Config()

    mode = settings.mode or json.loads(conf.get_json("mode")) or "client"
    _insert(conf, "mode", mode, "zenoh.mode")
    router, peer_listen = ((SECURE_ROUTER_ENDPOINT, SECURE_PEER_LISTEN) if settings.secure
                           else (DEFAULT_ROUTER_ENDPOINT, DEFAULT_PEER_LISTEN))
    if settings.connect:
        _insert(conf, "connect/endpoints", list(settings.connect), "zenoh.connect")
    elif mode == "client" and not json.loads(conf.get_json("connect/endpoints")):
        _insert(conf, "connect/endpoints", [router], "zenoh.connect")
    if settings.listen:
        _insert(conf, "listen/endpoints", list(settings.listen), "zenoh.listen")
    elif isinstance(json.loads(conf.get_json("listen/endpoints")), dict):
        # still Zenoh's per-mode default, which listens on every interface: keep it on loopback
        default = {"router": [router], "peer": [peer_listen], "client": []}[mode]
        _insert(conf, "listen/endpoints", default, "zenoh.listen")
    conf.insert_json5("scouting/multicast/enabled", "false")
    if json.loads(conf.get_json("transport/link/rx/max_message_size")) == ZENOH_DEFAULT_MAX_MESSAGE_BYTES:
        conf.insert_json5("transport/link/rx/max_message_size", str(MAX_MESSAGE_BYTES))  # unless a file set one
    if json.loads(conf.get_json(_BLOCK_KEY)) == ZENOH_DEFAULT_BLOCK_MAX_US:
        conf.insert_json5(_BLOCK_KEY, str(BLOCK_MAX_US))  # likewise
    if mode == "router":
        # read-only admin space: the conductor asks it whether the router's loop runs (ROUTER_PROBE_KEY)
        conf.insert_json5("adminspace", '{"enabled": true, "permissions": {"read": true, "write": false}}')
    if settings.secure:
        from .zenoh_secure import apply_secure

        apply_secure(conf, settings.secure, settings.identity)
    return conf


def zenoh_config(mode: str | None = None, connect=(), listen=(), config_file: str | None = None,
                 env=None, secure: str | None = None, identity: str | None = None) -> zenoh.Config:
    """Shorthand: ``zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447"])``; with
    ``secure=CERT_DIR, identity="master"`` the secure profile's (``zenoh_secure``)."""
    return build_config(ZenohSettings(mode, tuple(connect or ()), tuple(listen or ()), config_file,
                                      secure, identity if secure else None), env)


def settings_from_args(ns, identity: str | None = None) -> ZenohSettings:
    """The ``ZenohSettings`` of the flags ``add_zenoh_args`` declares; ``--secure`` (or
    ``DDTELEOP_SECURE``) takes ``identity``'s certificate."""
    secure = getattr(ns, "secure", None)
    return ZenohSettings(mode=getattr(ns, "mode", None), connect=tuple(getattr(ns, "connect", None) or ()),
                         listen=tuple(getattr(ns, "listen", None) or ()),
                         config_file=getattr(ns, "zenoh_config", None),
                         secure=secure, identity=identity if secure else None)


def _insert(conf: zenoh.Config, key: str, value, parameter: str) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(parameter, f"{value!r}: {exc}") from None


def multicast_enabled(conf: zenoh.Config) -> bool:
    return json.loads(conf.get_json("scouting/multicast/enabled")) is True
