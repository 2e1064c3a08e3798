"""What rmw_zenoh's graph cache checks of a liveliness token, ported for the tests.

A transcription of rmw_zenoh's ``liveliness::Entity::make(keyexpr)`` and
``keyexpr_to_qos`` (liveliness_utils.cpp, qos.cpp; see docs/ros2.md for the
commits): at least 9 parts, none empty; an endpoint needs 13; the QoS part six
``:`` fields with history as ``kind,depth``, deadline and lifespan as ``s,ns``
and liveliness as ``kind,s,ns``; an empty field means rmw_zenoh's own default.
Written apart from flexform/ros2/graph.py so that a token the graph would
reject fails here.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("NN", "MP", "MS", "SS", "SC")
#: rmw_zenoh's default_qos from Jazzy 0.2.3 on: reliable, volatile, keep last 42
DEFAULTS = {"reliability": 1, "durability": 2, "history": 1, "depth": 42}
INFINITE = (9223372036, 854775807)


@dataclass(frozen=True)
class Entity:
    domain: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node: str
    topic: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: dict | None = None


def demangle(text: str) -> str:
    return text.replace("%", "/")


def parse_qos(text: str) -> dict:
    parts = text.split(":")
    if len(parts) < 6:
        raise ValueError(f"QoS needs 6 fields: {text!r}")
    history = parts[2].split(",")
    deadline, lifespan, liveliness = (parts[3].split(","), parts[4].split(","),
                                      parts[5].split(","))
    if len(history) < 2 or len(deadline) < 2 or len(lifespan) < 2 or len(liveliness) < 3:
        raise ValueError(f"QoS field shapes: {text!r}")

    def field(value: str, name: str) -> int:
        return int(value) if value else DEFAULTS[name]

    def duration(pair: list[str]) -> tuple[int, int]:
        return INFINITE if not pair[0] and not pair[1] else (int(pair[0]), int(pair[1]))

    return {"reliability": field(parts[0], "reliability"),
            "durability": field(parts[1], "durability"),
            "history": field(history[0], "history"), "depth": field(history[1], "depth"),
            "deadline": duration(deadline), "lifespan": duration(lifespan),
            "liveliness": int(liveliness[0]) if liveliness[0] else 1}


def parse_entity(key: str) -> Entity:
    parts = key.split("/")
    if len(parts) < 9 or parts[0] != "@ros2_lv" or not all(parts):
        raise ValueError(f"not a liveliness token: {key!r}")
    kind = parts[5]
    if kind not in KINDS:
        raise ValueError(f"unknown entity kind {kind!r}")
    base = (int(parts[1]), parts[2], parts[3], parts[4], kind, demangle(parts[6]),
            demangle(parts[7]), parts[8])
    if kind == "NN":
        if len(parts) != 9:
            raise ValueError(f"a node token has 9 parts: {key!r}")
        return Entity(*base)
    if len(parts) != 13:
        raise ValueError(f"an endpoint token has 13 parts: {key!r}")
    return Entity(*base, demangle(parts[9]), parts[10], parts[11], parse_qos(parts[12]))
