"""``flexform agent``: one robot as its own OS process.

On the data plane it subscribes to exactly one key, its upstream's state
(or the formation reference), and it publishes its own state. Its robot's
body is a plant (agent/plant.py): the sim-world's odometry and command keys,
or a ROS 2 robot over rmw_zenoh (agent/ros_plant.py). It also hears the
control plane and the agents' liveliness tokens (to skip over lost robots).
Modes:

- lockstep: at tick k it waits for exactly the upstream message the link
  model says is due by k (control/uplink.py), then computes;
- realtime: it acts on the newest message sent before the tick whose
  (wall-clock) delay is over.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable

from flexform.agent.inflight import InFlight, newest_due
from flexform.agent.plant import Plant, PlantFactory, TickPose, world_plant
from flexform.agent.sensing import AgentSafety
from flexform.bus.codec import (
    Counters,
    FaultsMsg,
    OdomMsg,
    PlanMsg,
    StateMsg,
    StatusMsg,
    try_decode,
)
from flexform.bus.node import DELETE, BusNode, Inbound, update_alive
from flexform.bus.outbound import state_msg
from flexform.control.command import command, route_slots
from flexform.control.formation import HopChain
from flexform.control.hierarchy import Role, hop_arrays, max_depth, roles_without
from flexform.control.uplink import Uplink
from flexform.faults.links import LinkFault, LinkModel, link_keys
from flexform.ids import REF_ID
from flexform.plant.diffdrive import LagFeedforward
from flexform.scenarios import Scenario, ScenarioError, check_start_plan, parse_phase
from flexform.scenarios.live import with_live_phase
from flexform.xp import FLOAT

#: how long a lockstep agent waits for a message the link model says is due [s]
LOCKSTEP_WAIT = 2.0
#: delays the agent can honour from faults set at run time [s]
RUNTIME_MAX_DELAY = 2.0

#: the pose before the first tick
NO_POSE = TickPose(-1, 0.0, 0.0, 0.0, 0.0)


class Agent:
    """One robot's agent process: hears its plant (the pose that starts each tick) and
    exactly one data key (its upstream's state or the formation reference), keeps what
    it heard through the receive side (control/uplink.py: the link fault model, noise,
    the held state), and each tick publishes its own state downstream and a command to
    its plant (the world's cmd key by default, agent/plant.py).

    Lockstep: the tick waits for the upstream message the link model says is due;
    realtime: it acts on the newest odometry with whatever has arrived. A lost upstream
    (its liveliness token gone) makes it re-attach further up (control/hierarchy.py)."""

    def __init__(self, scenario: Scenario, robot: str, node: BusNode, mode: str,
                 seed: int | None = None, plant: PlantFactory | None = None) -> None:
        if robot not in scenario.robot_ids:
            raise ValueError(f"robot {robot!r} is not in scenario {scenario.name}")
        self.sc, self.robot, self.node, self.mode = scenario, robot, node, mode
        self.keys = node.keys
        self.state_key = self.keys.state(robot)
        self.bus_counters = Counters()
        self.plant: Plant = (plant or world_plant(scenario.dt, mode == "realtime"))(
            node, robot, self.bus_counters)
        self.seed = scenario.seed if seed is None else seed
        self.flown = scenario  # with the live phase switches of the plan (issue 15)
        self.live_changes = 0
        self.depth = max_depth(scenario.phases)
        self.uplink = Uplink((), self.depth, LinkModel(scenario.link_faults), scenario.noise,
                             self.seed, scenario.dt, min_horizon=RUNTIME_MAX_DELAY,
                             route_capacity=route_slots(scenario.phases, scenario.control))
        self.alive: set[str] = set()
        self.seen: set[str] = set()  # robots whose token we have seen at some point
        self.role: Role | None = None
        self._roles: dict[tuple[int, frozenset[str]], Role] = {}
        self._lost: frozenset[str] | None = None  # of seen - alive; None: to recompute
        self.phase = 0
        self.pending: dict[int, StateMsg] = {}  # lockstep: upstream messages by seq
        self.in_flight: InFlight = []  # realtime: (due, seq, msg), agent/inflight.py
        self.pose: TickPose | OdomMsg = NO_POSE  # the pose of the newest tick
        self.missing = 0
        self.skipped = 0  # realtime: ticks it never acted on (it fell behind the world)
        self.joined = False
        self.latency_sum, self.latency_n = 0.0, 0  # wall time from send to use [s]
        self.running = True
        self.feedforward = (LagFeedforward(scenario.plant, scenario.dt)
                            if scenario.control.compensate_lag else None)
        # the range scans in its odometry and the safety filter after the law; None: off
        self.safety = AgentSafety(scenario) if scenario.safety.on(scenario.world) else None
        self._handlers: dict[str, Callable[[Inbound], None]] = {
            "data": self._on_data, self.plant.tick_tag: self._on_tick_item,
            "alive": self._on_alive,
            "plan": self._on_plan_item, "faults": self._on_faults_item,
            **self.plant.handlers()}

    # ------------------------------------------------------------ set-up
    def start(self) -> None:
        k = self.keys
        self.plant.start()  # first: its ticks are the channel the loop waits on
        self.node.subscribe("plan", k.plan())
        self.node.subscribe("faults", k.faults())
        self.node.watch_liveliness("alive", k.all_alive("agent"))
        self.node.serve(k.status(self.robot), self.status)
        # every robot is there at the start (the world waits for all tokens), so
        # the first link is the natural one and listens from message 0
        self._set_role(self._role_for(0.0), tick=-1)
        self.node.declare_token(k.alive("agent", self.robot))

    def data_keys(self) -> tuple[str, ...]:
        subs = self.node.subscriptions()
        return (subs["data"],) if "data" in subs else ()

    def status(self) -> StatusMsg:
        counters = {k: int(v) for k, v in self.uplink.counters.items()}
        mean_latency = self.latency_sum / self.latency_n if self.latency_n else 0.0
        counters.update({"payloads": self.bus_counters.received, "missing": self.missing,
                         "skipped_ticks": self.skipped, "tick": max(self.pose.tick, 0),
                         "delivery_latency_us": round(mean_latency * 1e6),
                         "live": self.live_changes, **self.plant.counters()})
        if self.safety is not None:  # sensing (not a data key: the world's, in its odometry)
            counters.update(self.safety.status())
        counters.update({k: v for k, v in self.bus_counters.as_dict().items()
                         if k.startswith("rejected")})
        role = self.role
        return StatusMsg(robot=self.robot, role="agent", data_keys=self.data_keys(),
                         counters=counters, phase=self.phase,
                         upstream=role.upstream if role else "")

    def _role_for(self, t: float) -> Role:
        self.phase = self.flown.phase_at(t)
        # lost: seen, then gone. A robot never seen yet counts as there, so that
        # the order tokens arrive in at start-up cannot change the first links.
        lost = self._lost
        if lost is None:  # alive or seen changed since the last tick (rare)
            lost = self._lost = frozenset(self.seen - self.alive - {self.robot})
        role = self._roles.get((self.phase, lost))
        if role is None:  # (once per configuration, not per tick)
            role = roles_without(self.flown.phases[self.phase], lost)[self.robot]
            self._roles[(self.phase, lost)] = role
        return role

    def _set_role(self, role: Role, tick: int) -> None:
        if role is self.role:  # the usual tick (roles are cached)
            return
        if self.role is not None and role.upstream == self.role.upstream:
            if role.hops != self.role.hops:  # same upstream, new slot (a shape change)
                kinds, params = hop_arrays({self.robot: role}, [self.robot], self.depth)
                self.hops = HopChain(kinds[0], params[0])
            self.role = role
            return
        self.role = role
        self.data_key = (self.keys.reference() if role.upstream == REF_ID
                         else self.keys.state(role.upstream))
        self.node.listen("data", self.data_key)
        self.uplink.relink(True, tick)
        self.pending.clear()
        self.in_flight.clear()
        self.src_key, self.dst_key = link_keys(role.upstream, self.robot)
        kinds, params = hop_arrays({self.robot: role}, [self.robot], self.depth)
        self.hops = HopChain(kinds[0], params[0])  # one robot's: on Python floats

    # ------------------------------------------------------------ inbox
    def handle(self, item: Inbound) -> None:
        """One inbox item, by the tag of the subscription it came from."""
        self._handlers[item.tag](item)

    def _on_tick_item(self, item: Inbound) -> None:
        pose = self.plant.tick(item)
        if pose is not None and pose.tick > self.pose.tick:
            if self.pose.tick >= 0:
                self.skipped += pose.tick - self.pose.tick - 1
            self.pose = pose
            self.on_tick()

    def _on_plan_item(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.bus_counters, "plan")
        if isinstance(msg, PlanMsg):
            self._on_plan(msg)

    def _on_faults_item(self, item: Inbound) -> None:
        msg = try_decode(item.payload, self.bus_counters, "faults")
        if isinstance(msg, FaultsMsg):
            self._on_faults(msg)

    def _on_alive(self, item: Inbound) -> None:
        rid = update_alive(self.alive, item)
        if item.kind != DELETE:
            self.seen.add(rid)
        self._lost = None

    def _on_data(self, item: Inbound) -> None:
        assert self.role is not None
        if item.key != self.data_key:
            return  # a sample from the previous subscription, still in the inbox
        sender = self.role.upstream
        msg = try_decode(item.payload, self.bus_counters, "state", sender)
        if not isinstance(msg, StateMsg):
            return
        if self.mode == "lockstep":
            if msg.seq > self.uplink.held_seq:
                self.pending[msg.seq] = msg
            return
        fate = self.uplink.fate(msg.seq, [(sender, self.robot)], self.src_key, self.dst_key)
        if bool(fate.delivered):
            due = item.arrived + float(fate.delay)
            self.in_flight.append((due, msg.seq, msg))

    def _on_plan(self, msg: PlanMsg) -> None:
        target = msg.args.get("robot")
        if msg.command == "start":
            check_start_plan(msg.args, self.sc)  # a wrong scenario file ends the process
            self._adopt_live(msg.args.get("live", []))
        elif msg.command == "stop":
            self.running = False
        elif msg.command == "kill" and target == self.robot:
            os._exit(137)  # a crash: no clean-up, the token goes when the socket closes
        elif msg.command == "pause" and target == self.robot:
            time.sleep(float(msg.args.get("duration", 1.0)))  # frozen, like SIGSTOP
            self._drop_backlog()

    def _adopt_live(self, entries: object) -> None:
        """The plan's live phase switches (each ``{tick, phase}``), all of them: an
        agent that missed one announcement has them from the next plan."""
        if not isinstance(entries, list) or len(entries) == self.live_changes:
            return
        flown = self.sc
        try:
            for entry in entries:
                tick = int(entry["tick"])
                phase = parse_phase(entry["phase"], "plan", self.sc, tick * self.sc.dt)
                flown = with_live_phase(flown, tick, phase)
        except (ScenarioError, KeyError, TypeError, ValueError):
            self.bus_counters.reject("plan")
            return
        self.flown, self.live_changes = flown, len(entries)
        self._roles.clear()  # phase indices now count the live phases too
        self.depth = max(self.depth, max_depth(flown.phases))

    def _drop_backlog(self) -> None:
        """After a freeze: forget the ticks that piled up, keep the rest."""
        items, tag = self.node.drain(), self.plant.tick_tag
        ticks = [i for i in items if i.tag == tag]
        self.node.requeue([i for i in items if i.tag != tag] + ticks[-1:])

    def _on_faults(self, msg: FaultsMsg) -> None:
        """Runtime faults: their start/end count from now (this agent's sim time)."""
        now = self.pose.t
        try:
            extra = [LinkFault.from_dict({**spec, "start": now + float(spec.get("start", 0.0)),
                                          "end": now + float(spec.get("end", math.inf))})
                     for spec in msg.links]
        except (ValueError, TypeError):
            self.bus_counters.reject("faults")
            return
        self.uplink.model = LinkModel(self.sc.link_faults + tuple(extra))

    # ------------------------------------------------------------ control
    def on_tick(self) -> None:
        k = self.pose.tick
        if not self.joined:
            self.joined = True
            if k > 0:  # a restarted agent joins mid-run: nothing earlier reaches it
                self.uplink.relink(True, k, forget=True)
        self._set_role(self._role_for(self.pose.t), tick=k)
        assert self.role is not None
        up = self.role.upstream
        upstream_alive = up == REF_ID or up not in self.seen or up in self.alive
        if self.mode == "lockstep":
            if k > 0 and upstream_alive:
                self.uplink.sent(k - 1, [(self.role.upstream, self.robot)], self.src_key,
                                 self.dst_key, True)
            msg = self._wait_for(int(self.uplink.due(k).newest))
        else:
            self.in_flight, msg = newest_due(self.in_flight, time.monotonic(), k,
                                             int(self.uplink.held_seq), self.uplink.counters)
        if msg is not None:
            self._accept(msg)
        self._act(k)

    def _wait_for(self, seq: int) -> StateMsg | None:
        """Lockstep: block (handling other traffic) until message ``seq`` is here."""
        if seq < 0:
            return None
        deadline = time.monotonic() + LOCKSTEP_WAIT
        deferred: list[Inbound] = []
        upstream = self.role.upstream if self.role else REF_ID
        while seq not in self.pending:
            if upstream != REF_ID and upstream in self.seen and upstream not in self.alive:
                break
            item = self.node.next(max(deadline - time.monotonic(), 0.0), on="data")
            if item is None:
                break
            if item.tag == self.plant.tick_tag:
                deferred.append(item)  # a later tick's odometry (the world gave up on us)
                continue
            self._handlers[item.tag](item)
        if deferred:
            self.node.requeue(deferred)
        msg = self.pending.pop(seq, None)
        if msg is None:
            self.missing += 1
        if self.pending:  # (usually empty now: no scan)
            for old in [s for s in self.pending if s <= seq]:
                del self.pending[old]
        return msg

    def _accept(self, msg: StateMsg) -> None:
        self.latency_sum += max(time.time() - msg.stamp, 0.0)
        self.latency_n += 1
        vector = (msg.x, msg.y, msg.theta, msg.ref_v, msg.ref_omega)
        noisy = self.role is not None and self.role.upstream != REF_ID
        self.uplink.accept(True, vector, msg.seq, noisy, self.src_key, self.dst_key, self.hops)

    def _act(self, k: int) -> None:
        p = self.pose
        target, tr = command(self.uplink, k, self.sc.control, p.x, p.y, p.theta, self.sc.gains)
        if self.safety is not None:  # after the law, before the motors' feed-forward
            self.safety.take(p)
            tr = self.safety(p.x, p.y, p.theta, tr)
        if self.feedforward is not None:  # the motor lag's, as the engine applies it
            lim = self.sc.limits
            v, omega = self.feedforward(tr.v, tr.omega, lim.v_max, lim.omega_max, FLOAT)
            tr = tr._replace(v=v, omega=omega)
        now = time.time()
        # the command first: the world waits for it; the state is for the next tick.
        # The checked constructors make NaN/inf 0 and clip to the codec's bounds
        # (never crash on maths), so encode needs not decode them again.
        self.plant.actuate(k, tr.v, tr.omega, now)
        self.node.publish(self.state_key, state_msg(
            self.robot, k, p.t, now, p.x, p.y, p.theta, target.v, target.omega, target.x,
            target.y, target.theta, tr.e_l, tr.e_theta, tr.e_r,
            self.role.upstream if self.role else "",
            0.0 if self.safety is None else self.safety.correction))

    def loop(self) -> None:
        plant = self.plant
        while self.running:  # a plan's stop wakes it (bus/node.py), a signal ends it
            item = self.node.next(plant.watch_every, on=plant.tick_tag)
            if item is not None:
                if self.mode == "realtime":
                    self._handle_batch(item)
                else:
                    self.handle(item)
            plant.idle()  # (a ROS robot whose ticks or odometry stopped is stopped)

    def _handle_batch(self, first: Inbound) -> None:
        """Realtime: take everything waiting, act once on the newest tick, so a
        robot that fell behind catches up instead of working off a backlog."""
        items, tag = [first, *self.node.drain()], self.plant.tick_tag
        ticks = [i for i in items if i.tag == tag]
        for item in items:
            if item.tag != tag:
                self.handle(item)
        self.bus_counters.received += max(len(ticks) - 1, 0)  # superseded by a newer tick
        if ticks:
            self.handle(ticks[-1])

