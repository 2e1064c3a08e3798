"""Zenoh security blocks: user/password auth, mutual TLS and the router's access control.

Everything here is plain data (dicts that are valid JSON5) built from ids
and :class:`bus.keys.Keys`; no file is read or written. The tool layer
(launcher/secure.py) decides which robots exist and whom each may hear,
and writes the files.

The access control is the router's (``access_control`` in zenoh 1.10):
default deny, and one policy per identity. A message is checked where it
crosses the router: *ingress* is what a process sends into the router
(its puts, declarations, replies), *egress* what the router hands it (the
samples it subscribed to, the queries its queryable answers). So reading a
key takes two grants: declaring the subscriber (ingress) and receiving the
puts (egress). Writing a key takes one: ``put`` ingress.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from flexform.bus.keys import Keys
from flexform.ids import REF_ID

ROBOT_USER_PREFIX = "robot-"
"""A robot's user name is ``robot-<id>``."""

SERVICE_USERS = ("world", "supervisor", "observer", "operator")
"""The user names of the other identities."""


def robot_user(robot_id: str) -> str:
    """The user name of robot ``robot_id``'s agent."""
    return f"{ROBOT_USER_PREFIX}{robot_id}"


@dataclass(frozen=True)
class Grant:
    """What one identity may do, as key expressions per kind of access.

    writes: ``put`` ingress. reads: subscribe and receive puts. tokens: hold
    a liveliness token. watches: subscribe to liveliness tokens (and their
    history). serves: declare a queryable, be asked, reply. asks: query and
    receive replies. discovers: hear of the others' subscribers, queryables and
    liveliness subscribers (a zenoh 1.10 client sends a put only once the
    router told it someone subscribes; without this grant a robot's command
    never leaves its process, because the world subscribes ``robot/*/cmd``,
    which no robot-own key expression includes).
    """

    user: str
    writes: tuple[str, ...] = ()
    reads: tuple[str, ...] = ()
    tokens: tuple[str, ...] = ()
    watches: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()
    asks: tuple[str, ...] = ()
    discovers: tuple[str, ...] = ()
    cert_name: str | None = field(default=None)  #: the TLS common name, when TLS is on


#: (Grant field, zenoh message names, flow) -> one zenoh rule each
_RULES: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("writes", ("put",), "ingress"),
    ("reads", ("declare_subscriber",), "ingress"),
    ("reads", ("put",), "egress"),
    ("tokens", ("liveliness_token",), "ingress"),
    ("watches", ("declare_liveliness_subscriber", "liveliness_query"), "ingress"),
    ("watches", ("liveliness_token",), "egress"),
    ("serves", ("declare_queryable", "reply"), "ingress"),
    ("serves", ("query",), "egress"),
    ("asks", ("query",), "ingress"),
    ("asks", ("reply",), "egress"),
    ("discovers", ("declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"),
     "egress"),
)


def _rules(grant: Grant, index: int) -> list[dict[str, Any]]:
    rules = []
    for name, messages, flow in _RULES:
        keys = getattr(grant, name)
        if keys:
            rules.append({"id": f"p{index}-{name}-{flow}", "messages": list(messages),
                          "flows": [flow], "permission": "allow", "key_exprs": list(keys)})
    return rules


def access_control(grants: Iterable[Grant]) -> dict[str, Any]:
    """The router's ``access_control`` block: default deny, one policy per grant.

    A grant with a ``cert_name`` matches only a session that shows both the
    user name and a TLS certificate of that common name (zenoh ANDs the
    properties of one subject).
    """
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for i, grant in enumerate(grants):
        own = _rules(grant, i)
        subject: dict[str, Any] = {"id": f"s{i}-{grant.user}", "usernames": [grant.user]}
        if grant.cert_name is not None:
            subject["cert_common_names"] = [grant.cert_name]
        rules.extend(own)
        subjects.append(subject)
        policies.append({"id": f"p{i}-{grant.user}", "rules": [r["id"] for r in own],
                         "subjects": [subject["id"]]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# --- the swarm's identities -----------------------------------------------------------


def _every(keys: Keys) -> str:
    return f"{keys.root}/**"


def robot_grant(keys: Keys, robot_id: str, upstreams: Iterable[str]) -> Grant:
    """Robot ``robot_id``: writes its own state and command, holds its own token,
    answers its own status, may ask a router to relink; hears its odometry, the plan,
    the faults, the agents' tokens and the world's, and every robot it may listen to
    (``upstreams``; :data:`REF_ID` stands for the formation reference)."""
    ups = sorted(set(upstreams))
    reads = [keys.odom(robot_id), keys.plan(), keys.faults()]
    reads += [keys.reference() if u == REF_ID else keys.state(u) for u in ups]
    return Grant(
        user=robot_user(robot_id),
        writes=(keys.state(robot_id), keys.cmd(robot_id)),
        reads=tuple(reads),
        tokens=(keys.alive("agent", robot_id),),
        watches=(keys.all_alive("agent"), keys.alive("world", "world")),
        serves=(keys.status(robot_id),),
        asks=(keys.relink("*"),),  # its router's, when its commands reach nobody
        discovers=(_every(keys),),
    )


def world_grant(keys: Keys, robot_ids: Iterable[str]) -> Grant:
    """The world: writes every robot's odometry, the clock and the truth; hears
    every command, the reference and the plan; watches agents and supervisor."""
    return Grant(
        user="world",
        writes=(*(keys.odom(r) for r in robot_ids), keys.clock(), keys.truth()),
        reads=(keys.all_cmds(), keys.reference(), keys.plan()),  # it subscribes robot/*/cmd
        tokens=(keys.alive("world", "world"),),
        watches=(keys.all_alive("agent"), keys.all_alive("supervisor")),
        serves=(keys.status("world"),),
        discovers=(_every(keys),),
    )


def supervisor_grant(keys: Keys, robot_ids: Iterable[str]) -> Grant:
    """The supervisor: writes the plan, the reference and the link faults
    (``flexform faults`` runs with its identity); hears the clock, states,
    truth and faults; asks every agent and the world for their status."""
    ids = tuple(robot_ids)
    return Grant(
        user="supervisor",
        writes=(keys.plan(), keys.reference(), keys.faults(), keys.operator()),
        reads=(keys.clock(), keys.all_states(), keys.truth(), keys.faults(),  # robot/*/state
               keys.request()),
        tokens=(keys.alive("supervisor", "supervisor"),),
        watches=(keys.all_alive("agent"), keys.all_alive("world")),
        asks=(*(keys.status(r) for r in ids), keys.status("world")),
        discovers=(_every(keys),),
    )


def observer_grant(keys: Keys) -> Grant:
    """The observer: reads everything of this swarm, asks for status, writes nothing."""
    every = _every(keys)
    return Grant(user="observer", reads=(every,), watches=(every,), asks=(every,),
                 discovers=(every,))


def operator_grant(keys: Keys) -> Grant:
    """The operator (``flexform drive``, ``flexform formation set``): asks the
    supervisor on ctl/request and hears its answers and status on ctl/operator;
    it steers only through the supervisor, which applies the scenario's limits."""
    return Grant(user="operator", writes=(keys.request(),), reads=(keys.operator(),),
                 discovers=(_every(keys),))


def swarm_grants(keys: Keys, upstreams: Mapping[str, Iterable[str]]) -> list[Grant]:
    """Every identity of a swarm whose robots may listen to ``upstreams[id]``."""
    ids = list(upstreams)
    return [*(robot_grant(keys, r, upstreams[r]) for r in ids), world_grant(keys, ids),
            supervisor_grant(keys, ids), observer_grant(keys), operator_grant(keys)]


# --- config blocks ---------------------------------------------------------------------


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of one TLS identity: the CA that signs every certificate,
    this identity's certificate and its private key."""

    ca: str
    certificate: str
    private_key: str


def _tls_block(tls: TlsFiles, *, listen: bool) -> dict[str, Any]:
    side = "listen" if listen else "connect"
    return {"root_ca_certificate": tls.ca, f"{side}_certificate": tls.certificate,
            f"{side}_private_key": tls.private_key, "enable_mtls": True,
            "verify_name_on_connect": True}


def client_config(user: str, password: str, tls: TlsFiles | None = None,
                  connect: Iterable[str] = ()) -> dict[str, Any]:
    """A client's zenoh config: its user and password, its TLS identity if any,
    multicast scouting off; ``connect`` endpoints if given (a process's
    ``--connect`` replaces them)."""
    conf: dict[str, Any] = {
        "mode": "client",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}},
    }
    if connect:
        conf["connect"] = {"endpoints": list(connect)}
    if tls is not None:
        conf["transport"]["link"] = {"tls": _tls_block(tls, listen=False)}
    return conf


def router_config(dictionary_file: str, grants: Iterable[Grant], tls: TlsFiles | None = None,
                  listen: Iterable[str] = ()) -> dict[str, Any]:
    """The router's zenoh config: the user/password dictionary, the access
    control of ``grants``, its TLS identity (clients must show one too)."""
    conf: dict[str, Any] = {
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": dictionary_file}}},
        "access_control": access_control(grants),
    }
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    if tls is not None:
        conf["transport"]["link"] = {"tls": _tls_block(tls, listen=True)}
    return conf
