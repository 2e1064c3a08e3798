"""The link model: what happens to a message between two robots.

One model for every kind of run. It is applied on the receiving side of a
directed link ``src->dst`` ("ref" is the formation reference) and decides,
per message, from the run's seed, the link and the message's sequence number
(its send tick):

- drop: independent loss with probability ``drop``, and/or bursty loss
  (Gilbert-Elliott: a good/bad Markov chain advanced once per message,
  ``burst_enter`` = P(good->bad), ``burst_exit`` = P(bad->good), loss
  probability ``burst_loss`` in the bad state); ``down`` drops everything;
- latency with jitter: delay = latency + jitter·U(-1, 1), clipped at 0;
- reordering: with probability ``reorder`` a message is held back a further
  ``reorder_delay`` so later ones overtake it;
- duplication: with probability ``duplicate`` the message arrives twice.

Faults are scheduled: a fault applies to messages sent in [start, end)
(simulated seconds). Several faults on one link combine: drop, duplicate
and reorder as independent events, latency and jitter add, down if any is
down, and the last listed burst model wins.

In lockstep and in the in-process engine a delay is a number of ticks:
a message sent at tick j with a delay of d ticks is due at tick j + d + 1
(the information rule: at tick k a robot sees what was sent by k - 1), and
a receiver uses the newest message due (older ones arriving after it are
"late"). faults/delivery.py holds that rule, vectorized, for both; measurement
noise on what a robot hears from another robot (faults/noise.py) is drawn from
the same random numbers.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, NamedTuple

import msgspec
import numpy as np
from msgspec import Meta

from flexform.faults.rng import (
    CH_DROP,
    CH_REORDER,
    stable_id,
    uniform,
)
from flexform.ids import MAX_ID_LEN
from flexform.schema import MAX_SECONDS, FieldError, Record, convert, number


class FaultSpecError(FieldError):
    """A link fault specification is malformed; the message names the field."""


Probability = number(0.0, 1.0)
Delay = number(0.0, MAX_SECONDS, " s")
#: "src->dst": robot ids, "ref" (the reference) or "*" (any), blanks around them allowed
_END = rf"\s*(?:\*|[A-Za-z0-9_-]{{1,{MAX_ID_LEN}}})\s*"
LINK_PATTERN = rf"\A{_END}->{_END}\Z"


class LinkFault(Record, frozen=True):
    """One scheduled fault on the links matching ``link`` ("src->dst", ``*`` any)."""

    field_error: ClassVar[type[FieldError]] = FaultSpecError

    link: Annotated[str, Meta(pattern=LINK_PATTERN,
                              description="'src->dst' (robot ids, ref or *)")] = "*->*"
    start: Delay = 0.0
    end: Annotated[float, Meta(ge=0.0, extra={"unit": " s"})] = math.inf
    drop: Probability = 0.0
    burst_enter: Probability = 0.0
    burst_exit: Probability = 1.0
    burst_loss: Probability = 1.0
    latency: Delay = 0.0
    jitter: Delay = 0.0
    duplicate: Probability = 0.0
    reorder: Probability = 0.0
    reorder_delay: Delay = 0.05
    down: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.end <= self.start:
            raise FaultSpecError("end", f"must be after start ({self.start}), got {self.end}")

    @property
    def source(self) -> str:
        return self.link.partition("->")[0].strip()

    @property
    def destination(self) -> str:
        return self.link.partition("->")[2].strip()

    def matches(self, src: str, dst: str) -> bool:
        return self.source in ("*", src) and self.destination in ("*", dst)

    def active(self, t: float) -> bool:
        return self.start <= t < self.end

    @property
    def max_delay(self) -> float:
        return self.latency + self.jitter + self.reorder_delay * (self.reorder > 0)

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> LinkFault:
        """Build from a scenario/bus map; unknown keys are errors, not silence."""
        try:
            return convert(spec, cls)
        except FieldError as err:
            raise FaultSpecError(err.field, err.reason) from None

    def to_dict(self) -> dict[str, Any]:
        out = msgspec.structs.asdict(self)
        if math.isinf(self.end):
            del out["end"]  # open-ended: said by leaving it out
        return out


class LinkParams(NamedTuple):
    """Effective fault parameters, one array element per link."""

    drop: np.ndarray
    burst_enter: np.ndarray
    burst_exit: np.ndarray
    burst_loss: np.ndarray
    latency: np.ndarray
    jitter: np.ndarray
    duplicate: np.ndarray
    reorder: np.ndarray
    reorder_delay: np.ndarray
    down: np.ndarray


class Fate(NamedTuple):
    """What the link does to one message (arrays over links/trials)."""

    delivered: np.ndarray  #: bool
    delay: np.ndarray  #: seconds after the send
    duplicated: np.ndarray  #: bool: a second copy arrives too
    burst_bad: np.ndarray  #: bool: Gilbert-Elliott state after this message


@dataclass(frozen=True)
class LinkModel:
    """A fault schedule plus the run's seed: decides every message's fate."""

    faults: tuple[LinkFault, ...] = ()

    @classmethod
    def from_specs(cls, specs: Iterable[Mapping[str, Any] | LinkFault]) -> LinkModel:
        return cls(tuple(s if isinstance(s, LinkFault) else LinkFault.from_dict(s) for s in specs))

    def with_faults(self, specs: Iterable[Mapping[str, Any] | LinkFault]) -> LinkModel:
        return LinkModel(self.faults + LinkModel.from_specs(specs).faults)

    @property
    def max_delay(self) -> float:
        """Longest delay any fault can give (seconds): sizes delivery buffers."""
        return max((f.max_delay for f in self.faults), default=0.0)

    def params(self, links: Sequence[tuple[str, str]], t: float) -> LinkParams:
        """Effective parameters of each link for messages sent at time t."""
        columns = [self._combine(src, dst, t) for src, dst in links]
        return LinkParams(*(np.array(c) for c in zip(*columns, strict=True))) if columns else \
            LinkParams(*(np.zeros(0) for _ in LinkParams._fields))

    def _combine(self, src: str, dst: str, t: float) -> tuple[float, ...]:
        keep = keep_dup = keep_reorder = 1.0
        latency = jitter = reorder_delay = 0.0
        enter, leave, burst_loss, down = 0.0, 1.0, 1.0, False
        for f in self.faults:
            if not (f.active(t) and f.matches(src, dst)):
                continue
            keep *= 1.0 - f.drop
            keep_dup *= 1.0 - f.duplicate
            keep_reorder *= 1.0 - f.reorder
            latency += f.latency
            jitter += f.jitter
            reorder_delay = max(reorder_delay, f.reorder_delay if f.reorder > 0 else 0.0)
            if f.burst_enter > 0:
                enter, leave, burst_loss = f.burst_enter, f.burst_exit, f.burst_loss
            down = down or f.down
        return (1.0 - keep, enter, leave, burst_loss, latency, jitter, 1.0 - keep_dup,
                1.0 - keep_reorder, reorder_delay, down)

    def any_active(self, t: float) -> bool:
        return any(f.active(t) for f in self.faults)


def link_keys(src: Sequence[str] | str, dst: Sequence[str] | str) -> tuple[np.ndarray, np.ndarray]:
    """Stable integer ids of link ends, for the random numbers."""
    def ids(names: Sequence[str] | str) -> np.ndarray:
        if isinstance(names, str):
            return np.asarray(stable_id(names), dtype=np.uint64)
        return np.array([stable_id(n) for n in names], dtype=np.uint64)
    return ids(src), ids(dst)


def decide(params: LinkParams, seed, src_key, dst_key, seq, burst_bad) -> Fate:
    """Fate of the message with sequence number ``seq`` on each link.

    ``seed`` may be an array over trials (shape (B, 1)) and the link keys
    arrays over links (shape (N,)); everything broadcasts. ``burst_bad`` is
    each link's Gilbert-Elliott state before this message.
    """
    burst_bad = np.asarray(burst_bad, dtype=bool)
    shape = np.broadcast_shapes(np.shape(seed), np.shape(src_key), np.shape(dst_key),
                                np.shape(seq), burst_bad.shape, np.shape(params.drop))
    if not _any_fault(params):
        # the exact outcome of the draws below when nothing is configured
        never = np.zeros(shape, dtype=bool)
        return Fate(~never, np.zeros(shape), never, never)
    channels = np.arange(CH_DROP, CH_REORDER + 1, dtype=np.uint64).reshape(-1, *[1] * len(shape))
    u_drop, flip, u_burst_loss, u_jitter, u_dup, u_reorder = uniform(
        seed, src_key, dst_key, seq, channels)  # one draw per channel, all at once
    bad = np.where(burst_bad, flip >= params.burst_exit, flip < params.burst_enter)
    lost = (u_drop < params.drop) | (bad & (u_burst_loss < params.burst_loss))
    delivered = ~(lost | params.down)
    held_back = u_reorder < params.reorder
    delay = np.maximum(params.latency + params.jitter * (2.0 * u_jitter - 1.0), 0.0)
    delay = delay + np.where(held_back, params.reorder_delay, 0.0)
    duplicated = delivered & (u_dup < params.duplicate)
    return Fate(delivered, delay, duplicated, bad)


def _any_fault(params: LinkParams) -> bool:
    return bool(np.any(params.drop > 0) or np.any(params.burst_enter > 0)
                or np.any(params.latency > 0) or np.any(params.jitter > 0)
                or np.any(params.duplicate > 0) or np.any(params.reorder > 0)
                or np.any(params.down))


#: the fate of every message on a link without an active fault (0-d: broadcasts)
NO_FAULT = Fate(np.asarray(True), np.asarray(0.0), np.asarray(False), np.asarray(False))
