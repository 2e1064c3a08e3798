"""Who follows whom: each robot's upstream and the hops to its target point.

Section IV / Fig. 4 of the paper: the first subgroup's leader tracks the
formation reference; a following subgroup's leader tracks the column point
(24) behind the preceding subgroup's leader; a member tracks its line slot
(22)/(23) beside its subgroup leader. So every robot listens to exactly one
upstream. When upstream robots are lost, a robot composes their hops with
its own and listens to the next live robot up the hierarchy, so a missing
robot does not take its subtree down.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from flexform.control.formation import COLUMN, LINE
from flexform.ids import REF_ID, RobotRef
from flexform.schema import MAX_SECONDS, FieldError, Record, number

Hop = tuple[int, float]  #: (LINE, lateral offset s) or (COLUMN, spacing l_d)


#: widest lateral offset and longest column spacing [m]
MAX_SPAN = 1e4


# The formation's structure in one phase, as a scenario's [[phases]] declares it.
class Member(Record, frozen=True):
    robot: RobotRef
    offset: number(-MAX_SPAN, MAX_SPAN, " m")  #: signed lateral offset s [m]: > 0 left

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.offset == 0:
            raise FieldError("offset", "a member must sit beside its leader (offset != 0)")


class Subgroup(Record, frozen=True):
    leader: RobotRef
    follows: RobotRef | None = None  #: leader of the preceding subgroup; None: the reference
    spacing: number(0.0, MAX_SPAN, " m") = 0.0  #: column spacing l_d behind it [m]
    members: tuple[Member, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.follows is not None and self.spacing <= 0:
            raise FieldError("spacing", "a following subgroup needs a column spacing > 0")


class Formation(Record, frozen=True, kw_only=True):
    """A formation: its subgroups, and a name ("" until its scenario or the live
    change that brings it names it)."""

    name: str = ""
    subgroups: tuple[Subgroup, ...]


class Phase(Formation, frozen=True, kw_only=True):
    """A formation from ``start`` on."""

    start: number(0.0, MAX_SECONDS, " s") = 0.0


@dataclass(frozen=True)
class Role:
    """A robot's place in one phase: whom it listens to and how it gets its point."""

    robot: str
    upstream: str  #: a robot id, or REF_ID for the first subgroup's leader
    hops: tuple[Hop, ...]  #: applied in order to the upstream's reference state
    leader: str  #: its subgroup's leader (itself if it leads)

    @property
    def kind(self) -> str:
        if self.upstream == REF_ID and not self.hops:
            return "formation-leader"
        return "subgroup-leader" if self.leader == self.robot else "member"


def natural_roles(phase: Phase) -> dict[str, Role]:
    """Each robot's role with every robot present."""
    roles: dict[str, Role] = {}
    for group in phase.subgroups:
        if group.follows is None:
            roles[group.leader] = Role(group.leader, REF_ID, (), group.leader)
        else:
            roles[group.leader] = Role(group.leader, group.follows, ((COLUMN, group.spacing),),
                                       group.leader)
        for m in group.members:
            roles[m.robot] = Role(m.robot, group.leader, ((LINE, m.offset),), group.leader)
    return roles


def roles_without(phase: Phase, lost: Iterable[str] = ()) -> dict[str, Role]:
    """Roles when the robots in ``lost`` are gone: skip over them, composing hops."""
    natural = natural_roles(phase)
    lost = set(lost)
    roles = {}
    for rid, role in natural.items():
        upstream, hops = role.upstream, role.hops
        while upstream in lost:
            above = natural[upstream]
            upstream, hops = above.upstream, above.hops + hops
        roles[rid] = Role(rid, upstream, hops, role.leader)
    return roles


def hop_arrays(roles: dict[str, Role], order: Sequence[str], depth: int) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
    """Hops of the robots in ``order`` as (kinds, params) arrays of shape (N, depth),
    padded with identity LINE hops of offset 0 (see flexform.control.formation.apply_hops)."""
    kinds = np.full((len(order), depth), LINE, dtype=np.int8)
    params = np.zeros((len(order), depth))
    for i, rid in enumerate(order):
        hops = roles[rid].hops
        if len(hops) > depth:
            raise ValueError(f"robot {rid} needs {len(hops)} hops, more than depth {depth}")
        for h, (kind, param) in enumerate(hops):
            kinds[i, h], params[i, h] = kind, param
    return kinds, params


def max_depth(phases: Sequence[Phase]) -> int:
    """Longest hop chain any robot can need (all its ancestors lost)."""
    longest = 1
    for phase in phases:
        natural = natural_roles(phase)
        for role in natural.values():
            chain, up = len(role.hops), role.upstream
            while up != REF_ID:
                chain += len(natural[up].hops)
                up = natural[up].upstream
            longest = max(longest, chain)
    return longest
