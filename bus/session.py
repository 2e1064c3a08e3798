"""Zenoh session factory shared by every process.

Every program takes the same ``--mode --connect --listen --config --swarm``
flags (:func:`add_bus_arguments`), turns them into a :class:`BusConfig`
(:func:`bus_config_from_args`) and opens its session with
:func:`session_scope`, which retries while the router is not up yet and
always closes.

Precedence, lowest first: built-in defaults, the ``FLEXFORM_*``
environment variables (read when the parser is built), command-line flags.
A zenoh config file (``--config``) is the base of the zenoh configuration;
its connect and listen endpoints are the defaults (flags win), the
BusConfig's mode and endpoints are written over it, and multicast scouting
is always switched off.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import socket
import time
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import zenoh

from flexform.bus.keys import Keys
from flexform.errors import RunFailedError, UsageError

ZENOH_MODES = ("peer", "client", "router")
"""Zenoh session modes."""

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where clients and peers connect, and routers listen, unless told otherwise."""

PEER_LISTEN = "tcp/127.0.0.1:0"
"""A peer's listener when none is given (zenoh's own default is every interface)."""

ENV_MODE = "FLEXFORM_ZENOH_MODE"
ENV_CONNECT = "FLEXFORM_ZENOH_CONNECT"
ENV_LISTEN = "FLEXFORM_ZENOH_LISTEN"
ENV_CONFIG = "FLEXFORM_ZENOH_CONFIG"
ENV_SWARM = "FLEXFORM_SWARM"
ENV_EXPRESS = "FLEXFORM_EXPRESS"

OPEN_TIMEOUT = 10.0
"""Default deadline of :func:`open_session`, s."""

_ENDPOINT_RE = re.compile(
    r"(?P<proto>tcp|udp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})"
)


class BusError(RunFailedError):
    """The bus could not be reached or configured (the CLI prints it in one line, exit 1)."""


class BadConfigError(UsageError, ValueError):
    """A zenoh config file that zenoh cannot read (the CLI prints it in one line, exit 2)."""


#: where zenoh's Rust code raised, as its error texts append it: " at /path/x.rs:12."
_RUST_PLACE = re.compile(r"\s+at /\S+\.rs:\d+\.?")


def zenoh_reason(err: BaseException) -> str:
    """A zenoh error as a user reads it: the message without the Rust source paths."""
    return _RUST_PLACE.sub("", str(err)).strip()


def validate_endpoint(endpoint: str, *, listen: bool = False) -> str:
    """Return ``endpoint`` if it looks like ``tcp/HOST:PORT`` (or ``udp/``, ``tls/``).

    Port 0 (any free port) is accepted for listen endpoints only.

    Raises
    ------
    ValueError
        With the offending endpoint and the expected form.
    """
    match = _ENDPOINT_RE.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        expected = "expected tcp/HOST:PORT, udp/HOST:PORT or tls/HOST:PORT"
        raise ValueError(f"bad zenoh endpoint {endpoint!r}: {expected}")
    port = int(match["port"])
    if port > 65535 or (port == 0 and not listen):
        raise ValueError(f"bad zenoh endpoint {endpoint!r}: port {port} out of range")
    return endpoint


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    Parameters
    ----------
    mode : {"client", "peer", "router"}
    connect : tuple of str, optional
        Endpoints to connect to. Default ``(DEFAULT_ENDPOINT,)`` for clients
        and peers, ``()`` for routers.
    listen : tuple of str, optional
        Endpoints to listen on. Default ``(DEFAULT_ENDPOINT,)`` for routers,
        ``()`` otherwise (a peer then listens on ``PEER_LISTEN``).
    config_file : str, optional
        A zenoh JSON5 config file to start from.
    swarm : str
        Swarm name, the second chunk of every key (see :class:`bus.keys.Keys`).
    express : bool
        Publish with zenoh's express flag (each message flushed on its own).
        Off by default: zenoh then batches what is queued at the same moment,
        which measured faster for a lockstep tick (docs/performance.md).
    """

    mode: str = "client"
    connect: tuple[str, ...] | None = None
    listen: tuple[str, ...] | None = None
    config_file: str | None = None
    swarm: str = "default"
    express: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ZENOH_MODES:
            raise ValueError(f"mode must be one of {ZENOH_MODES}, got {self.mode!r}")
        router = self.mode == "router"
        # a config file's own endpoints are the defaults: a host's file says
        # where its router is, flags still win (docs/multihost.md)
        file_connect, file_listen = _file_endpoints(self.config_file, self.mode)
        connect = _endpoints(self.connect, file_connect if file_connect is not None
                             else () if router else (DEFAULT_ENDPOINT,), listen=False)
        listen = _endpoints(self.listen, file_listen if file_listen is not None
                            else (DEFAULT_ENDPOINT,) if router else (), listen=True)
        if self.mode == "client" and not connect:
            raise ValueError("a client needs at least one connect endpoint")
        object.__setattr__(self, "connect", connect)
        object.__setattr__(self, "listen", listen)
        Keys(self.swarm)  # validates the swarm name

    @property
    def keys(self) -> Keys:
        """The key schema of this swarm."""
        return Keys(self.swarm)


def _endpoints(
    value: Iterable[str] | str | None, default: tuple[str, ...], *, listen: bool
) -> tuple[str, ...]:
    """Normalise an endpoint list (None means the default), validating each."""
    if value is None:
        return default
    items = _split([value] if isinstance(value, str) else value)
    return tuple(validate_endpoint(item, listen=listen) for item in items)


def _file_endpoints(
    path: str | None, mode: str
) -> tuple[tuple[str, ...] | None, tuple[str, ...] | None]:
    """The connect and listen endpoints a zenoh config file sets (None: not set).

    Zenoh also takes a per-mode map (``{router: [...], peer: [...]}``): then
    the list for ``mode``.
    """
    if path is None:
        return None, None
    try:
        conf = zenoh.Config.from_file(path)
    except zenoh.ZError:
        return None, None  # zenoh_config names the problem when the session opens
    found: list[tuple[str, ...] | None] = []
    for key in ("connect/endpoints", "listen/endpoints"):
        value = json.loads(conf.get_json(key))
        if isinstance(value, dict):
            value = value.get(mode)
        found.append(tuple(str(v) for v in value) if isinstance(value, list) and value else None)
    return found[0], found[1]


def _split(values: Iterable[str]) -> tuple[str, ...]:
    """Split comma-separated items and drop blanks."""
    return tuple(part.strip() for value in values for part in value.split(",") if part.strip())


# --- command line ------------------------------------------------------------------


class _EndpointList(argparse.Action):
    """Repeatable, comma-separated endpoint option; the first use replaces the default."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        current = getattr(namespace, self.dest, None)
        if current is None or current is self.default:
            current = ()
        setattr(namespace, self.dest, (*current, *_split([str(values)])))


def _env_list(name: str) -> tuple[str, ...] | None:
    value = os.environ.get(name)
    return None if value is None else _split([value])


def express_from_env() -> bool:
    """FLEXFORM_EXPRESS=1 (or true, yes): publish with zenoh's express flag."""
    return os.environ.get(ENV_EXPRESS, "").strip().lower() in ("1", "true", "yes")


def add_bus_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add ``--mode --connect --listen --config --swarm --express`` to ``parser``.

    Defaults come from FLEXFORM_ZENOH_MODE, FLEXFORM_ZENOH_CONNECT,
    FLEXFORM_ZENOH_LISTEN (comma separated), FLEXFORM_ZENOH_CONFIG,
    FLEXFORM_SWARM and FLEXFORM_EXPRESS, read now. Returns the parser.
    """
    group = parser.add_argument_group("bus")
    group.add_argument(
        "--mode", choices=ZENOH_MODES, default=os.environ.get(ENV_MODE, "client"),
        help=f"zenoh session mode (env {ENV_MODE}; default client)",
    )  # fmt: skip
    group.add_argument(
        "--connect", action=_EndpointList, default=_env_list(ENV_CONNECT), metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable or comma separated (env {ENV_CONNECT}; "
        f"default {DEFAULT_ENDPOINT} unless router)",
    )  # fmt: skip
    group.add_argument(
        "--listen", action=_EndpointList, default=_env_list(ENV_LISTEN), metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable or comma separated (env {ENV_LISTEN}; "
        f"default {DEFAULT_ENDPOINT} for a router, {PEER_LISTEN} for a peer)",
    )  # fmt: skip
    group.add_argument(
        "--config", default=os.environ.get(ENV_CONFIG), metavar="FILE",
        help=f"zenoh JSON5 config file to start from (env {ENV_CONFIG})",
    )  # fmt: skip
    group.add_argument(
        "--swarm", default=os.environ.get(ENV_SWARM, "default"), metavar="NAME",
        help=f"swarm name, the key prefix flexform/<swarm>/ (env {ENV_SWARM}; default "
        f"'default'; flexform up prints its own)",
    )  # fmt: skip
    group.add_argument(
        "--express", action="store_true",
        default=express_from_env(),
        help=f"flush every message on its own (zenoh express; env {ENV_EXPRESS}=1): "
        "lower latency when idle, more CPU per message",
    )  # fmt: skip
    return parser


def bus_config_from_args(ns: argparse.Namespace) -> BusConfig:
    """Build a BusConfig from the namespace :func:`add_bus_arguments` fills."""
    return BusConfig(
        mode=ns.mode, connect=ns.connect, listen=ns.listen, config_file=ns.config,
        swarm=ns.swarm, express=ns.express,
    )  # fmt: skip


# --- zenoh ----------------------------------------------------------------------------


def _insert(conf: zenoh.Config, path: str, value: Any) -> None:
    """Set one config entry (zenoh takes JSON5 text, not Python values)."""
    try:
        conf.insert_json5(path, json.dumps(value))
    except zenoh.ZError as exc:
        raise ValueError(f"zenoh rejected {path}={value!r}: {exc}") from exc


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The zenoh configuration for ``cfg``.

    Multicast scouting is always off (endpoints are explicit). Gossip is off
    for clients, which only talk to their router; peers and routers keep it,
    because in zenoh 1.10 a router does not forward between two peers: peers
    must mesh directly, and learn each other's (loopback) listeners by gossip.
    """
    if cfg.config_file is not None:
        try:
            conf = zenoh.Config.from_file(cfg.config_file)
        except zenoh.ZError as exc:
            raise BadConfigError(f"bad zenoh config file {cfg.config_file}: "
                                 f"{zenoh_reason(exc)}") from None
    else:
        conf = zenoh.Config()
    listen = cfg.listen or ((PEER_LISTEN,) if cfg.mode == "peer" else ())
    _insert(conf, "mode", cfg.mode)
    _insert(conf, "connect/endpoints", list(cfg.connect or ()))
    _insert(conf, "listen/endpoints", list(listen))
    _insert(conf, "scouting/multicast/enabled", False)
    if cfg.mode == "client":
        _insert(conf, "scouting/gossip/enabled", False)
    _small_batches(conf)
    return conf


#: the largest batch [bytes] a flexform link sends and receives (zenoh's default: 65535)
BATCH_SIZE = 4096
_BATCH_PATHS = ("transport/link/tx/batch_size", "transport/link/rx/buffer_size")


def _small_batches(conf: zenoh.Config) -> None:
    """Batches of :data:`BATCH_SIZE`, unless a config file chose another size.

    zenoh reads each batch into a buffer of the link's batch size and hands
    out its messages without copying them, so a sample not yet taken from a
    subscriber's channel keeps its whole buffer alive. A process frozen for
    3 s (a SIGSTOP, a pause at load) then meets many small batches, a
    few messages each: with 64 kB buffers it held 2.3-10.5 MB more for
    seconds, with 4 kB ones 0.5-1.8 MB (benchmarks/bench_pause_memory). Our
    messages are a few hundred bytes; a larger one is fragmented by zenoh.
    The two ends of a link agree on the smaller size."""
    default = zenoh.Config()
    for path in _BATCH_PATHS:
        if conf.get_json(path) == default.get_json(path):
            _insert(conf, path, BATCH_SIZE)


def open_session(
    cfg: BusConfig,
    *,
    retries: int | None = None,
    backoff: float = 0.05,
    max_backoff: float = 1.0,
    timeout: float = OPEN_TIMEOUT,
) -> zenoh.Session:
    """Open a zenoh session, retrying with jittered exponential backoff.

    A client whose router is not up fails in ``zenoh.open`` at once; this
    retries until it succeeds, ``retries`` further attempts were made (no
    limit if None) or ``timeout`` seconds passed.

    Raises
    ------
    BusError
        When the deadline or the retries run out, naming mode, endpoints and
        the last zenoh error.
    """
    last_error: Exception | None = None
    deadline = time.monotonic() + timeout
    jitter = random.Random()
    attempt = 0
    while True:
        try:
            return zenoh.open(zenoh_config(cfg))
        except zenoh.ZError as exc:
            last_error = exc
        attempt += 1
        remaining = deadline - time.monotonic()
        if remaining <= 0 or (retries is not None and attempt > retries):
            break
        delay = min(backoff * 2 ** (attempt - 1), max_backoff) * jitter.uniform(0.5, 1.0)
        time.sleep(min(delay, remaining))
    raise BusError(
        f"could not open a zenoh {cfg.mode} session (connect={list(cfg.connect or ())}, "
        f"listen={list(cfg.listen or ())}) after {attempt} attempts in {timeout:g} s: "
        f"{zenoh_reason(last_error) if last_error else 'no attempt'}"
    )


@contextmanager
def session_scope(cfg: BusConfig, **open_kwargs: Any) -> Iterator[zenoh.Session]:
    """Open a session with :func:`open_session` and always close it."""
    session = open_session(cfg, **open_kwargs)
    try:
        yield session
    finally:
        session.close()


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago (for tests)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


TIME_MODES = ("lockstep", "realtime")


def add_time_mode_argument(parser: argparse.ArgumentParser) -> None:
    """``--time-mode lockstep|realtime`` (``--mode`` is zenoh's session mode)."""
    parser.add_argument(
        "--time-mode", choices=TIME_MODES, default="lockstep", dest="time_mode",
        help="lockstep: deterministic, as fast as the bus allows (default); realtime: the "
             "world steps on the wall clock",
    )  # fmt: skip
