"""The receiving end of a robot's one data link, vectorized over robots/trials.

Holds what a robot knows of its upstream and applies the link model
(faults/links.py) and measurement noise to it. The in-process engine keeps one
``Uplink`` of shape (trials, robots); a lockstep agent process keeps one of
shape () and, at every tick, waits for exactly the message
:meth:`Uplink.due` names. Both then call :meth:`Uplink.accept` and
:meth:`Uplink.target`, so the information rule, the faults and the noise
are one implementation.

Rule of the link change (new phase, lost or returning upstream, restart) at
tick k: messages the new upstream sent before k + 1 are never received
(a process subscribes at k and only k + 1 is certain to find the
subscription in place). Until its first message arrives the robot keeps
tracking what it held, with the hops it held it with.
"""

from __future__ import annotations

import numpy as np

from flexform.control.controller import target_point
from flexform.control.formation import HopChain, RefState, predict, robot_index
from flexform.control.route import RouteMemory, leading_columns
from flexform.faults.delivery import Arrivals, DeliveryBuffer
from flexform.faults.links import NO_FAULT, Fate, LinkModel, decide
from flexform.faults.noise import MeasurementNoise
from flexform.faults.rng import mix_keys
from flexform.xp import FLOAT

#: a control tick computed on upstream data older than this counts as stale [s]
STALE_AFTER = 0.1
COUNTERS = ("received", "dropped", "late", "stale", "duplicated")


class Uplink:
    """What a robot (or a batch of them) knows of its upstream, and the link to it.

    One object per receiving side: the engine keeps one of shape (trials,
    robots), an agent process one of shape (), whose state is then plain
    Python numbers (``held`` a RefState of floats, ints for ticks and
    counters), so the agent's tick runs the same code on floats
    (flexform/xp.py) with the same bits as the engine's arrays. Per tick:
    :meth:`sent` (the fate of the upstream's last message), :meth:`due`
    (which message to use), :meth:`accept` (hold it, with noise) and
    :meth:`target` (the point to track, with its hops).
    """

    def __init__(self, shape: tuple[int, ...], depth: int, model: LinkModel,
                 noise: MeasurementNoise, seed: np.ndarray | int, dt: float,
                 min_horizon: float = 0.0, dtype: type = np.float64,
                 route_capacity: int = 0) -> None:
        """``min_horizon`` [s]: longest delay the buffer must hold besides the
        model's own (a process whose faults can change at run time).
        ``dtype``: of the held states and hops, so of the targets (the engine's
        batch dtype; float64, as Python floats, for shape ()). ``route_capacity``
        > 0: column hops follow the upstream's recorded route (``[control] column
        = "route"``, control/route.py), with this many poses per robot."""
        self.shape, self.model, self.noise, self.dt = shape, model, noise, dt
        self.scalar = shape == ()
        self.xp = FLOAT if self.scalar else np
        self.dtype = np.dtype(dtype)
        self.seed = int(seed) if self.scalar else np.asarray(seed, dtype=np.uint64)
        horizon = max(model.max_delay, min_horizon)
        self.buffer = DeliveryBuffer(shape, int(np.ceil(horizon / dt)) + 3)
        self.burst_bad = self._full(False, bool)
        self.listen_from = self._full(0, np.int64)
        # plain-number summaries of those two, so a tick without faults or link
        # changes need not look at them: max(listen_from), any(burst_bad)
        self._listen_max, self._bursting = 0, False
        # x, y, θ, v, ω of the upstream's last message
        self.held = RefState(*(self._full(0.0, self.dtype) for _ in range(5)))
        self.held_tick = self._full(0, np.int64)
        self.held_seq = self._full(-1, np.int64)
        self.has_target = self._full(False, bool)
        # the hops the held data is used with: the chain every robot holds
        self.chain = HopChain(np.zeros((*shape[-1:], depth), dtype=np.int8),
                              np.zeros((*shape[-1:], depth), dtype=self.dtype))
        self.counters = {c: self._full(0, np.int64) for c in COUNTERS}
        self._link_states: dict[tuple[bytes, bytes], np.ndarray | int] = {}
        self._last_link: tuple = (None, None, 0)  # (src_key, dst_key, state) of the last call
        self._noisy_robots: dict[bytes, slice | np.ndarray] = {}
        self.route = RouteMemory(shape, route_capacity, self.dtype) if route_capacity else None
        self._route_hops: tuple[HopChain, np.ndarray, HopChain] | None = None

    def _full(self, value, dtype):
        """``value`` everywhere: a Python number for shape (), else an array."""
        return type(np.zeros((), dtype).item())(value) if self.scalar else \
            np.full(self.shape, value, dtype=dtype)

    def relink(self, mask: np.ndarray | bool, tick: int, *, forget: bool = False) -> None:
        """The robots in ``mask`` listen to a new upstream from ``tick`` on;
        ``forget``: they also lost their memory (a restarted process)."""
        xp = self.xp
        mask = bool(mask) if self.scalar else np.broadcast_to(np.asarray(mask, dtype=bool),
                                                              self.shape)
        self.buffer.reset(mask)
        self.held_seq = xp.where(mask, -1, self.held_seq)
        self.burst_bad = xp.where(mask, False, self.burst_bad)
        self.listen_from = xp.where(mask, tick + 1, self.listen_from)
        if xp.any(mask):
            self._listen_max = max(self._listen_max, tick + 1)
        if forget:
            self.has_target = xp.where(mask, False, self.has_target)
        if self.route is not None:  # another robot's route, or none remembered
            self.route.clear(mask)

    def sent(self, seq: int, links: list[tuple[str, str]], src_key, dst_key,
             upstream_sent: np.ndarray | bool) -> None:
        """The upstream sent message ``seq``: decide its fate on each link."""
        sent = bool(upstream_sent) if self.scalar else np.asarray(upstream_sent, dtype=bool)
        if seq < self._listen_max:  # some robots listen from a later message on
            sent = sent & (seq >= self.listen_from)
        fate = self.fate(seq, links, src_key, dst_key, sent)
        self.buffer.record(seq, fate, self.dt, sent)

    def fate(self, seq: int, links: list[tuple[str, str]], src_key, dst_key,
             sent: np.ndarray | bool = True) -> Fate:
        """The link model's decision on message ``seq`` (advances the burst
        state and counts drops where ``sent``); realtime agents call it directly.
        Its arrays broadcast to the uplink's shape (Python values for shape ())."""
        if not (self.model.faults and self.model.any_active(seq * self.dt)):
            # what decide() returns when nothing is configured: delivered at
            # once, and a message through a good link leaves the burst state good
            if self._bursting:
                self.burst_bad = self.burst_bad & self.xp.logical_not(sent)
                self._bursting = bool(self.xp.any(self.burst_bad))
            return NO_FAULT
        params = self.model.params(links, seq * self.dt)
        if self.scalar:
            params = type(params)(*(p[0] for p in params))
        fate = decide(params, self.seed, src_key, dst_key, seq, self.burst_bad)
        if self.scalar:  # (decide's numpy on one link, as Python values)
            fate = Fate(bool(fate.delivered), float(fate.delay), bool(fate.duplicated),
                        bool(fate.burst_bad))
        self.burst_bad = self.xp.where(sent, fate.burst_bad, self.burst_bad)
        self._bursting = bool(self.xp.any(self.burst_bad))
        self.counters["dropped"] += sent & self.xp.logical_not(fate.delivered)
        self.counters["duplicated"] += sent & fate.duplicated
        return fate

    def due(self, tick: int, running: np.ndarray | bool = True) -> Arrivals:
        """Which message each robot uses at ``tick`` (newest due; -1: none new)."""
        arrivals = self.buffer.arrivals(tick, self.held_seq)
        if running is True or np.asarray(running).all():
            self.counters["received"] += arrivals.arrived
            self.counters["late"] += arrivals.late
            return arrivals
        self.counters["received"] += np.where(running, arrivals.arrived, 0)
        self.counters["late"] += np.where(running, arrivals.late, 0)
        newest = np.where(running, arrivals.newest, -1)
        return Arrivals(newest, arrivals.arrived, arrivals.late)

    def accept(self, new: np.ndarray | bool, msg, seq, noisy: np.ndarray | bool, src_key,
               dst_key, hops: HopChain, owned: bool = False) -> None:
        """Take the upstream state ``msg`` (x, y, θ, v, ω: 5 floats for shape (),
        else an array (5, *shape)) sent at ``seq`` where ``new``; ``hops``: the
        chain to use it with (the engine's configuration's, an agent's own).
        ``owned``: ``msg`` is a fresh array the caller gives away (the engine's
        gather), used without a copy when it is already C-ordered in our dtype."""
        if self.scalar:
            self._accept_one(msg, int(seq), bool(noisy), src_key, dst_key, hops)
            if self.route is not None:
                self.route.record(True, self.held)
            return
        new = np.asarray(new, dtype=bool)
        # our copy, C-ordered whatever the caller's layout (a gather along the robot
        # axis is robot-major): everything computed from the held state inherits it
        msg = (np.asarray if owned else np.array)(msg, dtype=self.dtype, order="C")
        self._add_noise(msg, seq, np.asarray(noisy, dtype=bool), src_key, dst_key)
        if new.all():  # the usual tick: every robot heard its upstream
            self.held = RefState(*(np.broadcast_to(msg, (5, *self.shape)).copy()
                                   if msg.shape[1:] != self.shape else msg))
            self.held_tick = (np.array(seq, dtype=np.int64) if np.shape(seq) == self.shape
                              else np.broadcast_to(seq, self.shape).astype(np.int64))
            self.held_seq = self.held_tick.copy()
            self.has_target = np.ones(self.shape, dtype=bool)
            self.chain = hops
            self._record_route(new, msg)
            return
        self.held = RefState(*np.where(new, msg, np.stack(self.held)))
        self.held_tick = np.where(new, seq, self.held_tick)
        self.held_seq = np.where(new, seq, self.held_seq)
        self.has_target = self.has_target | new
        self.chain = self._merged_chain(new, hops)
        self._record_route(new, msg)

    def _record_route(self, new: np.ndarray, msg: np.ndarray) -> None:
        if self.route is not None:
            self.route.record(new, msg)

    def _merged_chain(self, new: np.ndarray, hops: HopChain) -> HopChain:
        """The hops after only the robots in ``new`` took ``hops``: ``hops`` if
        the others already held the same (the usual case: one configuration),
        else a chain of per-robot-and-trial hops."""
        held = self.chain
        if hops is held:
            return hops
        full = (*self.shape, hops.kinds.shape[-1])
        kinds = np.where(new[..., None], hops.kinds, held.kinds)
        params = np.where(new[..., None], hops.params, held.params).astype(self.dtype)
        if np.array_equal(kinds, np.broadcast_to(hops.kinds, full)) and np.array_equal(
                params, np.broadcast_to(hops.params, full)):
            return hops
        return HopChain(kinds, params)

    def _accept_one(self, msg, seq: int, noisy: bool, src_key, dst_key,
                    hops: HopChain) -> None:
        """:meth:`accept` for one robot, on Python floats."""
        x, y, theta, v, omega = map(float, msg)
        if noisy:
            components, noise = self.noise.sample_link(self._link_state(src_key, dst_key), seq)
            values = [x, y, theta, v, omega]
            for i, n in zip(components, noise, strict=True):
                values[i] += n
            x, y, theta, v, omega = values
        self.held = RefState(x, y, theta, v, omega)
        self.held_tick = self.held_seq = seq
        self.has_target = True
        self.chain = hops

    def _add_noise(self, msg: np.ndarray, seq, noisy: np.ndarray, src_key, dst_key) -> None:
        """Measurement noise on ``msg`` in place, drawn only for the links that
        carry it (``noisy``, per robot: not the reference's link)."""
        if not noisy.any():
            return
        link, seq = self._link_state(src_key, dst_key), np.asarray(seq)
        robots: slice | np.ndarray = slice(None)
        partial = not noisy.all()
        if partial:  # the noisy robots' columns only (the last axis)
            key = noisy.tobytes()
            robots = self._noisy_robots.get(key)
            if robots is None:
                robots = self._noisy_robots[key] = robot_index(noisy)
            link = link[..., robots]
            seq = seq[..., robots] if seq.ndim else seq
        components, noise = self.noise.sample_link(link, seq)
        if partial:
            # spread over every robot's column, -0.0 (the identity of +, for -0.0 too)
            # on the others': an add on a few columns of every trial is a short strided
            # loop per trial, 20x slower than one over the whole contiguous field
            spread = np.full((len(components), *msg.shape[1:]), -0.0, dtype=self.dtype)
            spread[..., robots] = noise
            noise = spread
        noise = noise.astype(self.dtype, copy=False)
        for i, component in enumerate(components):
            msg[component] += noise[i]

    def _link_state(self, src_key, dst_key) -> np.ndarray | int:
        """The random-number state of (seed, link), mixed once per link (a
        Python int for shape (), faults/rng.py)."""
        last = self._last_link
        if last[0] is src_key and last[1] is dst_key:  # the same key objects as the last tick
            return last[2]
        src, dst = np.asarray(src_key, dtype=np.uint64), np.asarray(dst_key, dtype=np.uint64)
        key = (src.tobytes(), dst.tobytes())
        state = self._link_states.get(key)
        if state is None:
            state = mix_keys(self.seed, int(src), int(dst)) if self.scalar else \
                mix_keys(self.seed, src, dst)
            self._link_states[key] = state
        self._last_link = (src_key, dst_key, state)
        return state

    def target(self, tick: int, compensate: bool, running: np.ndarray | bool = True
               ) -> tuple[RefState, np.ndarray | float]:
        """Each robot's target point at ``tick`` and the age of its data [s]."""
        age = self.age(tick, running)
        if self.route is None:
            # an agent's held state is Python floats: the hops need not check
            return target_point(self.held, age, compensate, self.chain,
                                FLOAT if self.scalar else None), age
        spacing, rest = self._route_chain()
        source = predict(self.held, age) if compensate else self.held
        point = self.route.point(self.held, source, spacing)
        if self.scalar:  # back on Python floats for the law (flexform/xp.py)
            point = RefState(*(float(f) for f in point))
        return rest.apply(point), age

    def source(self, tick: int, compensate: bool, running: np.ndarray | bool = True
               ) -> tuple[RefState, np.ndarray | float]:
        """The upstream's state at ``tick`` as each robot knows it (moved forward over
        its age if ``compensate``) and that age [s]: what the l-ψ law uses."""
        age = self.age(tick, running)
        return (predict(self.held, age) if compensate else self.held), age

    def age(self, tick: int, running: np.ndarray | bool = True) -> np.ndarray | float:
        """Age of each robot's held data at ``tick`` [s]; counts stale ticks."""
        age = (tick - self.held_tick) * self.dt
        if (age if self.scalar else age.max()) > STALE_AFTER + 1e-9:
            # (a tick without stale data skips the masks)
            stale = running & self.has_target & (age > STALE_AFTER + 1e-9)
            self.counters["stale"] += stale
        if not self.scalar:
            age = age.astype(self.dtype, copy=False)
        return age

    def _route_chain(self) -> tuple[np.ndarray, HopChain]:
        """Route mode: the spacing of each robot's leading column hops, taken on
        the recorded route, and the rest of its hops as a chain (prepared again
        only when the held chain changes)."""
        cached = self._route_hops
        if cached is not None and cached[0] is self.chain:
            return cached[1], cached[2]
        spacing, kinds, params = leading_columns(self.chain.kinds, self.chain.params)
        rest = HopChain(kinds, params.astype(self.dtype))
        if self.scalar:
            spacing = float(spacing)
        self._route_hops = (self.chain, spacing, rest)
        return spacing, rest
