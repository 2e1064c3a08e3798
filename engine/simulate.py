"""The in-process engine: a whole scenario in one process, batched over trials.

It runs exactly what the distributed swarm runs, with the same information
rule: at tick k a robot uses the newest upstream message due by k (sent at
k - 1 or earlier, see faults/links.py), passes downstream its measured pose and
the reference velocity of the point it tracks (EQUATIONS.md, finding 1),
and tracks its point with the law (control/controller.py). Link faults and
measurement noise come from faults/links.py with counter-based random numbers
keyed by (seed, link, seq), so a lockstep run of the real processes with the
same seed draws the same numbers. Arrays are (trials, robots); trials share
the scenario and differ by seed.

The engine computes in ``dtype`` (poses, messages, targets, the law): the
default float64 equals the lockstep swarm sample by sample; a float32 batch
runs the same code several times faster, for sweeps (docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from flexform.analysis.contacts import ClearanceMinima, ContactLog
from flexform.analysis.result import EngineResult, recorded_fields
from flexform.control.command import command, route_slots
from flexform.control.formation import HopChain, RefState
from flexform.control.hierarchy import hop_arrays, max_depth, roles_without
from flexform.control.uplink import Uplink
from flexform.engine.safety import SafetyStage
from flexform.faults.links import LinkModel, link_keys
from flexform.faults.process import process_schedule
from flexform.ids import REF_ID
from flexform.plant.actuation import applied_command
from flexform.plant.contact import ContactModel
from flexform.plant.diffdrive import Bodies, LagFeedforward
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios import Scenario
from flexform.scenarios.reference import build_reference

#: ticks of samples gathered before they are written into the (trials, ticks, robots) result
RECORD_BLOCK = 32


@dataclass
class _Links:
    """The data-plane links of one (phase, lost-robots) configuration."""

    upstream: np.ndarray  #: index of each robot's upstream, N for the reference
    names: list[tuple[str, str]]
    hops: HopChain  #: of (robots, depth), the same for every trial, in the engine's dtype
    src_key: np.ndarray
    dst_key: np.ndarray
    noisy: np.ndarray  #: bool: robot-to-robot links carry measurement noise
    sender: np.ndarray  #: ``upstream`` with the reference's N as 0: an index into the robots
    from_ref: tuple[int, ...]  #: the robots whose upstream is the reference


def _links_for(scenario: Scenario, phase: int, lost: frozenset[str], depth: int,
               dtype: type) -> _Links:
    ids = scenario.robot_ids
    roles = roles_without(scenario.phases[phase], lost)
    index = {rid: i for i, rid in enumerate(ids)} | {REF_ID: len(ids)}
    upstream = np.array([index[roles[r].upstream] for r in ids])
    names = [(roles[r].upstream, r) for r in ids]
    kinds, params = hop_arrays(roles, ids, depth)
    src_key, dst_key = link_keys([s for s, _ in names], [d for _, d in names])
    noisy = np.array([s != REF_ID for s, _ in names])
    from_ref = upstream == len(ids)
    return _Links(upstream, names, HopChain(kinds, params.astype(dtype)), src_key, dst_key,
                  noisy, np.where(from_ref, 0, upstream), tuple(np.flatnonzero(from_ref).tolist()))


def simulate(scenario: Scenario, seeds: Sequence[int] | np.ndarray | None = None, *,
             fields: Sequence[str] | None = None, dtype: type = np.float64,
             link_model: LinkModel | None = None,
             progress: Callable[[int, int], None] | None = None) -> EngineResult:
    """Run ``scenario`` once per seed (default: the scenario's seed), all at once.

    ``fields``: what to record (default: analysis/result.py's :func:`recorded_fields`).
    ``progress(done_ticks, total_ticks)`` is called about every 1% of the run.
    """
    seeds = np.atleast_1d(np.asarray([scenario.seed] if seeds is None else seeds, dtype=np.int64))
    model = link_model if link_model is not None else LinkModel(scenario.link_faults)
    fields = recorded_fields(scenario) if fields is None else tuple(fields)
    return _Engine(scenario, seeds, model, fields, dtype).run(progress)


class _Engine:
    def __init__(self, scenario: Scenario, seeds: np.ndarray, model: LinkModel,
                 fields: tuple[str, ...], dtype: type) -> None:
        self.sc, self.model, self.fields = scenario, model, fields
        self.dtype = np.dtype(dtype)
        self.B, self.N, self.K = len(seeds), len(scenario.robots), scenario.ticks
        self.seed_col = seeds.astype(np.uint64)[:, None]
        ref = build_reference(scenario)
        # (ticks, 5): the reference's message of each tick, x, y, θ, v, ω
        self.ref_msg = np.stack([ref.x[:self.K], ref.y[:self.K], ref.theta[:self.K],
                                 ref.v[:self.K], ref.omega[:self.K]], axis=1).astype(self.dtype)
        self.procs = process_schedule(scenario.process_faults, scenario.robot_ids, scenario.dt,
                                      scenario.ticks)
        # per tick, so that a tick without a process fault checks nothing per robot
        self.any_fresh = self.procs.fresh.any(axis=1)
        self.all_running = self.procs.running.all(axis=1)
        self.depth = max_depth(scenario.phases)
        self.horizon = int(np.ceil(model.max_delay / scenario.dt)) + 3
        # np.full, not np.zeros: it writes the pages in order now, where calloc's
        # lazily mapped zeros would be faulted in by the scattered block copies of
        # _record (2-3x slower, docs/performance.md)
        self.data = {f: np.full((self.B, self.K, self.N), 0, dtype=dtype) for f in fields}
        # Samples go to a (ticks, trials, robots) block first and into ``data`` every
        # RECORD_BLOCK ticks: a tick's row of ``data`` is a (trials, robots) slice with
        # one robot row per trial, a cache line apart; a block's is a run per trial.
        self._block = {f: np.zeros((min(RECORD_BLOCK, self.K), self.B, self.N), dtype=dtype)
                       for f in fields}
        # Both seen with one item per (trial, tick): the robots' row as raw bytes, so
        # the block's copy into ``data`` moves whole rows (bit for bit, NaN too) in a
        # loop per trial over its ticks, not a 4-element loop per (trial, tick).
        row = np.dtype((np.void, self.N * self.dtype.itemsize))
        self._rows = {f: (self._block[f].view(row)[..., 0], self.data[f].view(row)[..., 0])
                      for f in fields}
        self.events: list[tuple[float, str, str]] = []
        self._link_cache: dict[tuple[int, frozenset[str]], _Links] = {}
        self._config_ticks = self._configuration_changes()
        self._init_state(seeds)
        # robots with a body among obstacles: stop at contact (plant/contact.py)
        self.contact = None
        if scenario.world.active:
            self.contact = ContactModel(scenario.world, self.N, self.dtype)
            self.minima = ClearanceMinima(self.contact, (self.B, self.N))
            self.contact_log = ContactLog()

    def _configuration_changes(self) -> frozenset[int]:
        """Ticks at which the (phase, lost robots) configuration may change."""
        phase = np.array([self.sc.phase_at(k * self.sc.dt) for k in range(self.K)])
        lost = self.procs.lost[:self.K]
        changed = np.ones(self.K, dtype=bool)
        changed[1:] = (phase[1:] != phase[:-1]) | np.any(lost[1:] != lost[:-1], axis=1)
        return frozenset(np.flatnonzero(changed).tolist())

    def _init_state(self, seeds: np.ndarray) -> None:
        B, N, H = self.B, self.N, self.horizon
        start = np.array([r.start for r in self.sc.robots], dtype=self.dtype)
        self.x, self.y, self.theta = (np.tile(start[:, i], (B, 1)) for i in range(3))
        slots = route_slots(self.sc.phases, self.sc.control)
        self.uplink = Uplink((B, N), self.depth, self.model, self.sc.noise, self.seed_col,
                             self.sc.dt, dtype=self.dtype, route_capacity=slots)
        self.counters = self.uplink.counters
        # what each robot published, by tick: slot, (x, y, θ, v, ω), trial, robot (the
        # reference's messages are ref_msg): a slot's field is one contiguous copy
        self.outbox = np.zeros((H, 5, B, N), dtype=self.dtype)
        self.sent = np.zeros((H, N + 1), dtype=bool)
        self.cmd = (np.zeros((B, N), dtype=self.dtype), np.zeros((B, N), dtype=self.dtype))
        self.silent_ticks = np.zeros(N, dtype=np.int64)
        self.links: _Links | None = None
        self.trial_rows = np.arange(B)[:, None]
        # a diff-drive base (plant/diffdrive.py): the agents measure odometry, the truth
        # is recorded; None: the paper's unicycle, whose pose the agents know
        plant, dt = self.sc.plant, self.sc.dt
        self.bodies = Bodies(plant, dt, self.x, self.y, self.theta) if plant.diff_drive else None
        self.feedforward = (LagFeedforward(plant, dt, self.x) if self.sc.control.compensate_lag
                            else None)
        # each robot's range sensor and safety filter (control/safety.py); None: off
        self.safety = (SafetyStage(self.sc, self.seed_col, self.dtype)
                       if self.sc.safety.on(self.sc.world) else None)

    def links_at(self, k: int) -> _Links:
        key = (self.sc.phase_at(k * self.sc.dt), self.procs.lost_at(k, self.sc.robot_ids))
        if key not in self._link_cache:
            self._link_cache[key] = _links_for(self.sc, key[0], key[1], self.depth, self.dtype)
        return self._link_cache[key]

    def run(self, progress: Callable[[int, int], None] | None = None) -> EngineResult:
        every = max(self.K // 100, 1)
        for k in range(self.K):
            self.step(k)
            if progress is not None and (k + 1) % every == 0:
                progress(k + 1, self.K)
        t = np.arange(self.K) * self.sc.dt
        world = None if self.contact is None else self.minima.record(self.contact_log)
        counters = self.counters if self.safety is None else self.counters | self.safety.counters
        return EngineResult(self.sc, self.seed_col[:, 0].astype(np.int64), t, self.data,
                            counters, self.events, world=world)

    def step(self, k: int) -> None:
        if self.links is None or k in self._config_ticks:
            self._switch_links(k, self.links_at(k))
        links = self.links
        if self.any_fresh[k]:
            self.uplink.relink(np.broadcast_to(self.procs.fresh[k], (self.B, self.N)), k,
                               forget=True)
        running = True if self.all_running[k] else self.procs.running[k]
        self._deliver(k, links, running)
        pose = (self.x, self.y, self.theta) if self.bodies is None else self.bodies.measured()
        target, tracking = command(self.uplink, k, self.sc.control, *pose, self.sc.gains,
                                   running)
        if self.safety is not None:  # after the law, before the motors' feed-forward
            fresh = self.procs.fresh[k] if self.any_fresh[k] else None
            tracking = self.safety(k, (self.x, self.y, self.theta), pose, tracking, running,
                                   fresh)
        if self.feedforward is not None:
            tracking = self._compensate(k, tracking)
        self._command(tracking, running)
        self._record(k, target, tracking, running)
        self._publish(k, target, running, pose)
        if self.bodies is None:
            x, y, self.theta = unicycle_step(self.x, self.y, self.theta, *self.cmd, self.sc.dt)
        else:
            x, y, self.theta = self.bodies.step(self.x, self.y, self.theta, *self.cmd)
        if self.contact is not None:
            x, y = self._stop_at_contact(k, x, y)
        self.x, self.y = x, y
        if self.bodies is not None:
            self.bodies.settle(k, self.x, self.y, self.theta)

    def _stop_at_contact(self, k: int, x: np.ndarray, y: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """The step from the poses of tick k to (x, y), cut at contact; the
        clearance of tick k's poses goes into the run's minima."""
        clear = self.contact.clearance(self.x, self.y)
        self.minima.take(clear)
        x, y, hits = self.contact.step(self.x, self.y, x, y, self.sc.dt, clear)
        if hits is not None:
            self.contact_log.add(k, hits, self.N)
        return x, y

    def _compensate(self, k: int, tracking):
        """The motor lag's feed-forward, as each agent applies it to its command; a
        restarted agent's wheel model starts from rest, as a new process's does."""
        ff, lim = self.feedforward, self.sc.limits
        if self.any_fresh[k]:
            ff.left = np.where(self.procs.fresh[k], 0.0, ff.left)
            ff.right = np.where(self.procs.fresh[k], 0.0, ff.right)
        v, omega = ff(tracking.v, tracking.omega, lim.v_max, lim.omega_max)
        return tracking._replace(v=v, omega=omega)

    def _switch_links(self, k: int, links: _Links) -> None:
        if self.links is not None and links is not self.links:
            changed = links.upstream != self.links.upstream
            if np.any(changed):
                self.uplink.relink(np.broadcast_to(changed, (self.B, self.N)), k)
                names = [f"{links.names[i][1]}<-{links.names[i][0]}"
                         for i in np.flatnonzero(changed)]
                self.events.append((k * self.sc.dt, "relink", ", ".join(names)))
        self.links = links

    def _deliver(self, k: int, links: _Links, running: np.ndarray | bool) -> None:
        if k > 0:
            j = k - 1
            sent = self.sent[j % self.horizon][links.upstream] & running
            self.uplink.sent(j, links.names, links.src_key, links.dst_key, sent)
        arrivals = self.uplink.due(k, running)
        new = arrivals.newest >= 0
        if not new.any():
            return
        seq = arrivals.newest if new.all() else np.where(new, arrivals.newest, 0)
        if k > 0 and (arrivals.newest == k - 1).all():
            # the usual tick: everyone uses what its upstream published at k - 1
            msg = np.take(self.outbox[(k - 1) % self.horizon], links.sender, axis=-1)
            for i in links.from_ref:  # (one column each: faster than a fancy index)
                msg[:, :, i] = self.ref_msg[k - 1][:, None]
        else:
            msg = np.moveaxis(self.outbox[seq % self.horizon, :, self.trial_rows, links.sender],
                              -1, 0)
            if links.from_ref:
                ref = np.moveaxis(self.ref_msg[seq], -1, 0)
                msg = np.where(links.upstream == self.N, ref, msg)
        self.uplink.accept(new, msg, seq, links.noisy, links.src_key, links.dst_key,
                           links.hops, owned=True)

    def _record(self, k: int, target: RefState, tracking, running: np.ndarray) -> None:
        """Pose is ground truth; the rest is what the agent says (its state and
        command messages), so NaN while it is down, as a swarm recording has it."""
        values = {"x": self.x, "y": self.y, "theta": self.theta, "v": tracking.v,
                  "omega": tracking.omega, "target_x": target.x, "target_y": target.y,
                  "target_theta": target.theta, "e_l": tracking.e_l,
                  "e_theta": tracking.e_theta, "e_r": tracking.e_r,
                  "correction": 0.0 if self.safety is None else self.safety.correction}
        down = not np.asarray(running).all()
        row = k % RECORD_BLOCK
        flush = row == RECORD_BLOCK - 1 or k == self.K - 1
        for name in self.fields:
            value = values[name]
            if down and name not in ("x", "y", "theta"):
                value = np.where(running, value, np.nan)
            self._block[name][row] = value
            if flush:
                block, data = self._rows[name]
                data[:, k - row:k + 1] = block[:row + 1].T

    def _publish(self, k: int, target: RefState, running: np.ndarray | bool,
                 pose: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        """What each robot sends downstream: its measured pose and its target's (v, ω)."""
        slot = self.outbox[k % self.horizon]
        for i, value in enumerate((*pose, target.v, target.omega)):
            slot[i] = value
        self.sent[k % self.horizon, :self.N] = running
        self.sent[k % self.horizon, self.N] = True

    def _command(self, tracking, running: np.ndarray | bool) -> None:
        """The velocity the world applies: the agent's, limited, or a safe stop."""
        self.silent_ticks = np.where(running, 0, self.silent_ticks + 1)
        self.cmd = applied_command(
            running, tracking.v, tracking.omega, *self.cmd,
            self.silent_ticks * self.sc.dt, self.sc.limits.v_max, self.sc.limits.omega_max)
