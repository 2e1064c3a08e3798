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
"late"). :class:`DeliveryBuffer` holds that rule, vectorized, for both.
Measurement noise on what a robot hears from another robot
(:class:`MeasurementNoise`) is drawn the same way.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from functools import cached_property
from typing import Any, NamedTuple

import numpy as np

from model.rng import extend, extend_int, mix_keys, signed_unit, stable_id, uniform, uniform_int

# Channels of the counter-based random numbers (one per kind of decision).
_CH_DROP, _CH_BURST, _CH_BURST_LOSS, _CH_JITTER, _CH_DUP, _CH_REORDER = range(1, 7)
_CH_NOISE = 16  # + component index


class FaultSpecError(ValueError):
    """A link fault specification is malformed; the message names the field."""


@dataclass(frozen=True)
class LinkFault:
    """One scheduled fault on the links matching ``link`` ("src->dst", ``*`` any)."""

    link: str = "*->*"
    start: float = 0.0
    end: float = math.inf
    drop: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0
    latency: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay: float = 0.05
    down: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.link, str):
            raise FaultSpecError(f"link: expected 'src->dst' (ids or *), got {self.link!r}")
        src, sep, dst = self.link.partition("->")
        if not sep or not src.strip() or not dst.strip():
            raise FaultSpecError(f"link: expected 'src->dst' (ids or *), got {self.link!r}")
        for name in ("drop", "burst_enter", "burst_exit", "burst_loss", "duplicate", "reorder"):
            _check_number(name, getattr(self, name), low=0.0, high=1.0)
        for name in ("latency", "jitter", "reorder_delay", "start"):
            _check_number(name, getattr(self, name), low=0.0, high=1e6)
        _check_number("end", self.end, low=0.0, high=math.inf)
        if self.end <= self.start:
            raise FaultSpecError(f"end: must be after start ({self.start}), got {self.end}")
        if not isinstance(self.down, bool):
            raise FaultSpecError(f"down: must be true or false, got {self.down!r}")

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
        if not isinstance(spec, Mapping):
            raise FaultSpecError(f"a link fault must be a table, got {type(spec).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(spec) - known)
        if unknown:
            raise FaultSpecError(f"{unknown[0]}: unknown field (known: {', '.join(sorted(known))})")
        values = dict(spec)
        for key in ("start", "end", "drop", "burst_enter", "burst_exit", "burst_loss", "latency",
                    "jitter", "duplicate", "reorder", "reorder_delay"):
            if key in values and isinstance(values[key], int) and not isinstance(values[key], bool):
                values[key] = float(values[key])
        return cls(**values)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        if math.isinf(self.end):
            del out["end"]  # msgpack/TOML have no inf
        return out


def _check_number(name: str, value: object, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise FaultSpecError(f"{name}: must be a number, got {value!r}")
    if math.isnan(value) or not low <= value <= high:
        raise FaultSpecError(f"{name}: must be in [{low}, {high}], got {value!r}")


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
    channels = np.arange(_CH_DROP, _CH_REORDER + 1, dtype=np.uint64).reshape(-1, *[1] * len(shape))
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


def delay_ticks(delay: np.ndarray, dt: float) -> np.ndarray:
    """A delay in seconds as whole ticks (lockstep and engine)."""
    return np.rint(np.asarray(delay) / dt).astype(np.int64)


class Arrivals(NamedTuple):
    newest: np.ndarray  #: seq of the newest message due and newer than held, else -1
    arrived: np.ndarray  #: messages that became due at this tick
    late: np.ndarray  #: of those, how many were not used (a newer one was there)


class DeliveryBuffer:
    """The lockstep delivery rule, vectorized over a batch shape.

    Remembers the due tick of each of the last ``horizon`` messages of a
    link (one message per tick). :meth:`arrivals` at tick k answers which
    message a receiver should use: the newest one with due <= k. The engine
    holds one buffer for all (trials, robots); a lockstep agent holds one of
    shape () for its single upstream link and waits for exactly that message.
    """

    _NEVER = np.iinfo(np.int64).max

    def __init__(self, shape: tuple[int, ...], horizon: int) -> None:
        self.horizon = max(int(horizon), 2)
        # one link (an agent): plain Python numbers in and out, no 0-d arrays
        self._scalar = shape == ()
        self._seq = np.full((self.horizon, *shape), -1, dtype=np.int64)
        self._due = np.full((self.horizon, *shape), self._NEVER, dtype=np.int64)
        # How many consecutive messages up to ``_last`` went out on every link and
        # arrive at the next tick: from ``horizon`` on, the buffer holds exactly
        # those and arrivals() need not look at it (the usual run without faults).
        self._prompt, self._last = 0, -2

    def reset(self, mask: np.ndarray | bool = True) -> None:
        """Forget everything on the links where ``mask`` is true (link changed)."""
        if self._scalar:
            if bool(mask):
                self._seq[:], self._due[:], self._prompt = -1, self._NEVER, 0
            return
        mask = np.broadcast_to(np.asarray(mask, dtype=bool), self._seq.shape[1:])
        self._seq[:, mask] = -1
        self._due[:, mask] = self._NEVER
        if mask.any():
            self._prompt = 0

    def record(self, seq: int, fate: Fate, dt: float, sent: np.ndarray | bool = True) -> None:
        """Note that message ``seq`` was sent (where ``sent``) with this fate."""
        slot = seq % self.horizon
        if self._scalar:
            self._record_one(seq, slot, fate, dt, bool(sent))
            return
        sent = np.broadcast_to(np.asarray(sent, dtype=bool), self._seq.shape[1:])
        if np.ndim(fate.delivered) == 0 and np.ndim(fate.delay) == 0 and sent.all():
            # one fate for every link, all sent (a tick without faults): fill the slot
            ticks = 0 if fate is NO_FAULT else min(int(delay_ticks(fate.delay, dt)),
                                                   self.horizon - 2)
            self._seq[slot] = seq
            self._due[slot] = seq + ticks + 1 if fate.delivered else self._NEVER
            prompt = bool(fate.delivered) and ticks == 0
            self._prompt = self._prompt + 1 if prompt and seq == self._last + 1 else int(prompt)
            self._last = seq
            return
        self._prompt, self._last = 0, seq
        ticks = np.minimum(delay_ticks(fate.delay, dt), self.horizon - 2)
        due = np.where(fate.delivered & sent, seq + ticks + 1, self._NEVER)
        self._seq[slot] = np.where(sent, seq, -1)
        self._due[slot] = due

    def _record_one(self, seq: int, slot: int, fate: Fate, dt: float, sent: bool) -> None:
        """:meth:`record` for one link, on Python numbers."""
        delivered = sent and bool(fate.delivered)
        ticks = 0 if fate is NO_FAULT else min(int(delay_ticks(fate.delay, dt)),
                                               self.horizon - 2)
        self._seq[slot] = seq if sent else -1
        self._due[slot] = seq + ticks + 1 if delivered else self._NEVER
        prompt = delivered and ticks == 0
        self._prompt = self._prompt + 1 if prompt and seq == self._last + 1 else int(prompt)
        self._last = seq

    def arrivals(self, tick: int, held: np.ndarray) -> Arrivals:
        """Messages due at ``tick``; ``held`` is the seq each receiver holds (-1: none)."""
        if self._scalar:
            return self._arrivals_one(tick, int(held))
        if self._prompt >= self.horizon and tick == self._last + 1:
            # every slot holds one of the last messages, each due the tick after its
            # send: the one due now is the last, on every link
            newest = np.where(np.asarray(held) < self._last, self._last, -1)
            arrived = np.ones(self._seq.shape[1:], dtype=np.int64)
            return Arrivals(newest, arrived, (newest < 0).astype(np.int64))
        arrived = (self._due == tick).sum(axis=0)
        # The newest message due is usable if it is newer than the one held (then
        # it is the newest usable one; if not, no message due is newer).
        newest_due = np.where(self._due <= tick, self._seq, -1).max(axis=0)
        newest = np.where(newest_due > held, newest_due, -1)
        # Held is updated every tick, so a usable message is one due now: of the
        # messages due now, all but the one used are late.
        late = arrived - (newest >= 0)
        return Arrivals(newest, arrived, np.maximum(late, 0))

    def _arrivals_one(self, tick: int, held: int) -> Arrivals:
        """:meth:`arrivals` for one link, as Python ints (the same rule)."""
        if self._prompt >= self.horizon and tick == self._last + 1:
            newest = self._last if held < self._last else -1
            return Arrivals(newest, 1, int(newest < 0))
        arrived = int((self._due == tick).sum())
        newest_due = int(np.where(self._due <= tick, self._seq, -1).max())
        newest = newest_due if newest_due > held else -1
        return Arrivals(newest, arrived, max(arrived - (newest >= 0), 0))


@dataclass(frozen=True)
class MeasurementNoise:
    """Zero-mean uniform noise on what a robot hears from another robot.

    Amplitudes: ``position`` [m] on x and y, ``velocity`` [m/s] on v,
    ``angular`` [rad/s] on ω, ``heading`` [rad] on θ. The paper uses 0.02 on
    positions and velocities. Not applied to the formation reference.
    """

    position: float = 0.0
    velocity: float = 0.0
    angular: float = 0.0
    heading: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_number(f.name, getattr(self, f.name), low=0.0, high=1e3)

    @property
    def amplitudes(self) -> tuple[float, float, float, float, float]:
        """Per component of a state (x, y, θ, v, ω)."""
        return (self.position, self.position, self.heading, self.velocity, self.angular)

    @cached_property
    def _noisy(self) -> tuple[tuple[int, ...], tuple[float, ...]]:  # (once, not per draw)
        noisy = [i for i, a in enumerate(self.amplitudes) if a > 0.0]  # components with noise
        return tuple(noisy), tuple(self.amplitudes[i] for i in noisy)

    def sample(self, seed, src_key, dst_key, seq) -> tuple[np.ndarray, ...]:
        """Noise for each of (x, y, θ, v, ω), broadcast over the inputs."""
        shape = np.broadcast_shapes(np.shape(seed), np.shape(src_key), np.shape(dst_key),
                                    np.shape(seq))
        out = [np.zeros(shape) for _ in range(5)]
        components, drawn = self.sample_link(mix_keys(seed, src_key, dst_key), seq)
        for i, d in zip(components, drawn, strict=True):
            out[i] = np.broadcast_to(d, shape).copy() if d.shape != shape else d
        return tuple(out)

    def sample_link(self, link, seq, scale=1.0) -> tuple[tuple[int, ...], Any]:
        """Noise of message ``seq`` on a link ``link = model.rng.mix_keys(seed,
        src_key, dst_key)`` (mixed once per link): ``(components, noise)``, the
        indices into (x, y, θ, v, ω) with a non-zero amplitude and their noise
        stacked on a new first axis. Components without noise cost no draw (the
        draws are independent per component). ``scale`` (broadcasting against
        the links) multiplies the amplitudes. With Python ints for ``link`` and
        ``seq`` (an agent's one message): a tuple of Python floats, the same numbers."""
        components, amplitudes = self._noisy
        if type(link) is int and type(seq) is int:  # what extend() would take its int path for
            at_seq = extend_int(link, seq) if components else 0  # (no noise: no draw at all)
            return components, tuple([amp * scale * (2.0 * uniform_int(at_seq, _CH_NOISE + i) - 1.0)
                                      for i, amp in zip(components, amplitudes, strict=True)])
        if not components:
            return (), np.zeros((0, *np.shape(seq)))
        at_seq = extend(link, seq)
        shape = (-1, *[1] * at_seq.ndim)
        channels = (_CH_NOISE + np.array(components, dtype=np.uint64)).reshape(shape)
        amps = np.array(amplitudes).reshape(shape) * scale
        return components, signed_unit(extend(at_seq, channels), amps)
