"""The receiving end of a robot's one data link, vectorized over robots/trials.

Holds what a robot knows of its upstream and applies the link model
(model/links.py) and measurement noise to it. The in-process engine keeps one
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

from model.controller import target_point
from model.formation import HopChain, RefState, robot_index
from model.links import (
    NO_FAULT,
    Arrivals,
    DeliveryBuffer,
    Fate,
    LinkModel,
    MeasurementNoise,
    decide,
)
from model.rng import mix_keys

#: a control tick computed on upstream data older than this counts as stale [s]
STALE_AFTER = 0.1
COUNTERS = ("received", "dropped", "late", "stale", "duplicated")


class Uplink:
    def __init__(self, shape: tuple[int, ...], depth: int, model: LinkModel,
                 noise: MeasurementNoise, seed: np.ndarray | int, dt: float,
                 min_horizon: float = 0.0, dtype: type = np.float64) -> None:
        """``min_horizon`` [s]: longest delay the buffer must hold besides the
        model's own (a process whose faults can change at run time).
        ``dtype``: of the held states and hops, so of the targets (the engine's
        batch dtype; float64 for an agent process)."""
        self.shape, self.model, self.noise, self.dt = shape, model, noise, dt
        self.dtype = np.dtype(dtype)
        self.seed = np.asarray(seed, dtype=np.uint64)
        horizon = max(model.max_delay, min_horizon)
        self.buffer = DeliveryBuffer(shape, int(np.ceil(horizon / dt)) + 3)
        self.burst_bad = np.zeros(shape, dtype=bool)
        self.listen_from = np.zeros(shape, dtype=np.int64)
        # plain-number summaries of those two, so a tick without faults or link
        # changes need not look at them: max(listen_from), any(burst_bad)
        self._listen_max, self._bursting = 0, False
        # x, y, θ, v, ω of the upstream's last message
        self.held = np.zeros((5, *shape), dtype=self.dtype)
        self.held_tick = np.zeros(shape, dtype=np.int64)
        self.held_seq = np.full(shape, -1, dtype=np.int64)
        self.has_target = np.zeros(shape, dtype=bool)
        # The hops the held data is used with: (*shape, depth), or, while every
        # trial holds the same ones, an array that broadcasts to it (the
        # configuration's (robots, depth)), which apply_hops computes per robot.
        self.kinds = np.zeros((*shape, depth), dtype=np.int8)
        self.params = np.zeros((*shape, depth), dtype=self.dtype)
        self.counters = {c: np.zeros(shape, dtype=np.int64) for c in COUNTERS}
        self._link_states: dict[tuple[bytes, bytes], np.ndarray] = {}
        self._chain: HopChain | None = None
        self._noisy_robots: dict[bytes, slice | np.ndarray] = {}

    def relink(self, mask: np.ndarray | bool, tick: int, *, forget: bool = False) -> None:
        """The robots in ``mask`` listen to a new upstream from ``tick`` on;
        ``forget``: they also lost their memory (a restarted process)."""
        mask = np.broadcast_to(np.asarray(mask, dtype=bool), self.shape)
        self.buffer.reset(mask)
        self.held_seq = np.where(mask, -1, self.held_seq)
        self.burst_bad = np.where(mask, False, self.burst_bad)
        self.listen_from = np.where(mask, tick + 1, self.listen_from)
        if mask.any():
            self._listen_max = max(self._listen_max, tick + 1)
        if forget:
            self.has_target = np.where(mask, False, self.has_target)

    def sent(self, seq: int, links: list[tuple[str, str]], src_key, dst_key,
             upstream_sent: np.ndarray | bool) -> None:
        """The upstream sent message ``seq``: decide its fate on each link."""
        sent = np.asarray(upstream_sent, dtype=bool)
        if seq < self._listen_max:  # some robots listen from a later message on
            sent = sent & (seq >= self.listen_from)
        fate = self.fate(seq, links, src_key, dst_key, sent)
        self.buffer.record(seq, fate, self.dt, sent)

    def fate(self, seq: int, links: list[tuple[str, str]], src_key, dst_key,
             sent: np.ndarray | bool = True) -> Fate:
        """The link model's decision on message ``seq`` (advances the burst
        state and counts drops where ``sent``); realtime agents call it directly.
        Its arrays broadcast to the uplink's shape."""
        if not self.model.any_active(seq * self.dt):
            # what decide() returns when nothing is configured: delivered at
            # once, and a message through a good link leaves the burst state good
            if self._bursting:
                self.burst_bad = self.burst_bad & ~np.asarray(sent, dtype=bool)
                self._bursting = bool(self.burst_bad.any())
            return NO_FAULT
        params = self.model.params(links, seq * self.dt)
        if self.shape == ():
            params = type(params)(*(p[0] for p in params))
        fate = decide(params, self.seed, src_key, dst_key, seq, self.burst_bad)
        self.burst_bad = np.where(sent, fate.burst_bad, self.burst_bad)
        self._bursting = bool(self.burst_bad.any())
        self.counters["dropped"] += sent & ~fate.delivered
        self.counters["duplicated"] += sent & fate.duplicated
        return fate

    def due(self, tick: int, running: np.ndarray | bool = True) -> Arrivals:
        """Which message each robot uses at ``tick`` (newest due; -1: none new)."""
        arrivals = self.buffer.arrivals(tick, self.held_seq)
        running = np.asarray(running, dtype=bool)
        if running.all():
            self.counters["received"] += arrivals.arrived
            self.counters["late"] += arrivals.late
            return arrivals
        self.counters["received"] += np.where(running, arrivals.arrived, 0)
        self.counters["late"] += np.where(running, arrivals.late, 0)
        newest = np.where(running, arrivals.newest, -1)
        return Arrivals(newest, arrivals.arrived, arrivals.late)

    def accept(self, new: np.ndarray, msg: np.ndarray, seq: np.ndarray, noisy: np.ndarray,
               src_key, dst_key, kinds: np.ndarray, params: np.ndarray) -> None:
        """Take the upstream state ``msg`` (5, *shape) sent at ``seq`` where ``new``.

        ``kinds``, ``params``: the hops to use it with, (*shape, depth) or any
        shape that broadcasts to it (the engine passes its configuration's
        (robots, depth), an agent its (depth,))."""
        new = np.asarray(new, dtype=bool)
        # our copy, C-ordered whatever the caller's layout (a gather along the robot
        # axis is robot-major): everything computed from the held state inherits it
        msg = np.array(msg, dtype=self.dtype, order="C")
        self._add_noise(msg, seq, np.asarray(noisy, dtype=bool), src_key, dst_key)
        if new.all():  # the usual tick: every robot heard its upstream
            self.held = np.broadcast_to(msg, self.held.shape).copy() if msg.shape != \
                self.held.shape else msg
            self.held_tick = (np.array(seq, dtype=np.int64) if np.shape(seq) == self.shape
                              else np.broadcast_to(seq, self.shape).astype(np.int64))
            self.held_seq = self.held_tick.copy()
            self.has_target = np.ones(self.shape, dtype=bool)
            self.kinds, self.params = np.asarray(kinds), np.asarray(params, dtype=self.dtype)
            return
        self.held = np.where(new, msg, self.held)
        self.held_tick = np.where(new, seq, self.held_tick)
        self.held_seq = np.where(new, seq, self.held_seq)
        self.has_target = self.has_target | new
        full = (*self.shape, self.kinds.shape[-1])
        kinds_now = np.where(new[..., None], kinds, self.kinds)
        params_now = np.where(new[..., None], params, self.params).astype(self.dtype, copy=False)
        if np.array_equal(kinds_now, np.broadcast_to(kinds, full)) and np.array_equal(
                params_now, np.broadcast_to(params, full)):
            kinds_now, params_now = np.asarray(kinds), np.asarray(params, dtype=self.dtype)
        self.kinds, self.params = kinds_now, params_now

    def _add_noise(self, msg: np.ndarray, seq, noisy: np.ndarray, src_key, dst_key) -> None:
        """Measurement noise on ``msg`` in place, drawn only for the links that
        carry it (``noisy``, per robot: not the reference's link)."""
        if not noisy.any():
            return
        link, seq = self._link_state(src_key, dst_key), np.asarray(seq)
        robots: slice | np.ndarray = slice(None)
        if not noisy.all():  # the noisy robots' columns only (the last axis)
            key = noisy.tobytes()
            robots = self._noisy_robots.get(key)
            if robots is None:
                robots = self._noisy_robots[key] = robot_index(noisy)
            link = link[..., robots]
            seq = seq[..., robots] if seq.ndim else seq
        components, noise = self.noise.sample_link(link, seq)
        noise = noise.astype(self.dtype, copy=False)
        for i, component in enumerate(components):
            if msg.ndim == 1:  # one robot (an agent process): a 0-d view
                msg[component, ...] += noise[i]
            else:
                msg[component][..., robots] += noise[i]

    def _link_state(self, src_key, dst_key) -> np.ndarray:
        """The random-number state of (seed, link), mixed once per link."""
        src, dst = np.asarray(src_key, dtype=np.uint64), np.asarray(dst_key, dtype=np.uint64)
        key = (src.tobytes(), dst.tobytes())
        state = self._link_states.get(key)
        if state is None:
            state = self._link_states[key] = mix_keys(self.seed, src, dst)
        return state

    def target(self, tick: int, compensate: bool, running: np.ndarray | bool = True
               ) -> tuple[RefState, np.ndarray]:
        """Each robot's target point at ``tick`` and the age of its data [s]."""
        age = (tick - self.held_tick) * self.dt
        if age.max() > STALE_AFTER + 1e-9:  # (a tick without stale data skips the masks)
            stale = np.asarray(running) & self.has_target & (age > STALE_AFTER + 1e-9)
            self.counters["stale"] += stale
        age = age.astype(self.dtype, copy=False)
        return target_point(RefState(*self.held), age, self.kinds, self.params, compensate,
                            self._hop_chain()), age

    def _hop_chain(self) -> HopChain | None:
        """The held hops prepared as a HopChain while they are the same for every
        trial (they then are the very arrays accept() was given), else None."""
        chain = self._chain
        if chain is not None and chain.kinds is self.kinds and chain.params is self.params:
            return chain
        per_robot = self.kinds.ndim == 1 or (self.kinds.ndim == 2
                                             and self.shape[-1:] == self.kinds.shape[:1])
        self._chain = HopChain(self.kinds, self.params) if per_robot else None
        return self._chain
