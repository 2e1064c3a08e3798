"""Judging the multi-host runs (launcher/multihost.py): one verdict per check.

Each check takes the records of its runs (the supervisor's metrics.json, the
observer's report) and returns an :class:`Outcome`: pass or fail, one line
of figures, and the figures themselves for docs/multihost.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexform.analysis.metrics import CONVERGENCE_TOLERANCE, compute_metrics
from flexform.faults.links import LinkFault
from flexform.ids import REF_ID
from flexform.scenarios import Scenario

LOSS_ROBOT, LOSS_LINK = "4", "2->4"
"""The robot whose host gets kernel loss, and the one link of the link model
that carries the same loss in the simulation (robot 4 hears robot 2)."""

SIM_SEEDS = 4


@dataclass
class Outcome:
    check: str
    ok: bool
    text: str
    data: dict[str, Any] = field(default_factory=dict)


def _settled(metrics: dict[str, Any]) -> dict[str, tuple[float | None, float | None]]:
    return {rid: (m.get("settled_max_e_l"), m.get("settled_max_e_theta"))
            for rid, m in metrics.get("robots", {}).items()}


def _converged(metrics: dict[str, Any], mode: str = "realtime") -> tuple[bool, str]:
    """Every robot's settled error within CONVERGENCE_TOLERANCE[mode]."""
    tol_l, tol_th = CONVERGENCE_TOLERANCE[mode]
    settled = _settled(metrics)
    if not settled:
        return False, "no metrics.json"
    ok = all(e is not None and th is not None and e <= tol_l and th <= tol_th
             for e, th in settled.values())
    worst = max((e for e, _ in settled.values() if e is not None), default=float("nan"))
    worst_th = max((th for _, th in settled.values() if th is not None), default=float("nan"))
    return ok, (f"settled max e_l {worst:.3f} m, e_θ {worst_th:.3f} rad "
                f"(tolerance {tol_l} m, {tol_th} rad)")


def _completed(run: dict[str, Any]) -> bool:
    return not run["timed_out"] and bool(run["observer"].get("ended")) and bool(run["metrics"])


def check_converge(runs: list[dict[str, Any]], sc: Scenario) -> Outcome:
    """Judged as `make demo`'s summary judges a run of its time mode (realtime
    here); whether the stricter lockstep bound held too is reported."""
    run = runs[0]
    ok, text = _converged(run["metrics"], "realtime")
    strict, _ = _converged(run["metrics"], "lockstep")
    ok &= _completed(run) and run["supervisor_rc"] == 0
    tol = CONVERGENCE_TOLERANCE["lockstep"]
    return Outcome("converge", ok, f"{len(sc.robot_ids)} robots on 3 hosts: {text}; the "
                   f"lockstep bound {tol[0]} m, {tol[1]} rad {'held' if strict else 'did not'}",
                   {"settled": _settled(run["metrics"]), "lockstep_bound_held": strict})


def _gaps(times: list[float], dt: float) -> list[tuple[float, float]]:
    """Contiguous intervals of a sorted list of tick times."""
    out: list[tuple[float, float]] = []
    for t in times:
        if out and t - out[-1][1] <= 1.5 * dt:
            out[-1] = (out[-1][0], t)
        else:
            out.append((t, t))
    return out


def simulated_loss(sc: Scenario, rate: float) -> dict[str, float]:
    """Robot 4's error in the engine with the link model dropping ``rate`` on 2->4."""
    from flexform.engine.simulate import simulate

    faulty = sc.replace(link_faults=(LinkFault(link=LOSS_LINK, drop=rate),) if rate else ())
    result = simulate(faulty, seeds=np.arange(SIM_SEEDS) + sc.seed)
    trials = [compute_metrics(result, b)["robots"][LOSS_ROBOT] for b in range(SIM_SEEDS)]
    def mean(key: str) -> float | None:
        values = [m[key] for m in trials if m[key] is not None]
        return float(np.mean(values)) if values else None
    return {"rms_e_l": mean("rms_e_l"), "settled_max_e_l": mean("settled_max_e_l"),
            "dropped": float(result.counters["dropped"][:, -1].mean())}


def check_loss(runs: list[dict[str, Any]], sc: Scenario) -> Outcome:
    rows = []
    for run in runs:
        rate = int(run["name"].rsplit("-", 1)[1])  # loss-<proto>-<rate>
        status = run["observer"].get("status", {}).get(LOSS_ROBOT, {})
        sent = run["observer"].get("states_seen", {}).get("2", 0)
        robot = run["metrics"].get("robots", {}).get(LOSS_ROBOT, {})
        rows.append({"proto": run["proto"], "rate": rate, "completed": _completed(run),
                     "sent": sent, "received": status.get("received", 0),
                     "lost": max(sent - status.get("received", 0), 0),
                     "late": status.get("late", 0), "stale": status.get("stale", 0),
                     "rms_e_l": robot.get("rms_e_l"),
                     "settled_max_e_l": robot.get("settled_max_e_l")})
    sim = {rate: simulated_loss(sc, rate / 100) for rate in sorted({0, *(r["rate"] for r in rows)})}
    ok = bool(rows) and all(r["completed"] for r in rows)
    udp = [r for r in rows if r["proto"] == "udp" and r["rate"] > 0]
    ok &= all(r["lost"] > 0 for r in udp)  # the kernel's loss reached the receiver
    text = "; ".join(f"{r['proto']} {r['rate']}%: lost {r['lost']}/{r['sent']} late {r['late']} "
                     f"stale {r['stale']} rms e_l {_f(r['rms_e_l'])} (sim "
                     f"{_f(sim[r['rate']]['rms_e_l'])})" for r in rows)
    return Outcome("loss", ok, text, {"rows": rows, "sim": sim})


def _f(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def _fault_walls(run: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """Each network fault carried out: what -> (sim time, wall time)."""
    return {what: (t, wall) for t, what, _host, wall in run["faults_done"]}


def check_partition(runs: list[dict[str, Any]], sc: Scenario) -> Outcome:
    """Robot 1's host cut off: robot 2 re-attaches *during* the partition (wall
    time: sim time stands still when the world is held up), the world
    safe-stops robot 1, robot 1's token comes back after the heal, the run ends."""
    run, obs = runs[0], runs[0]["observer"]
    faults = _fault_walls(run)
    (t_cut, w_cut), (_, w_heal) = faults.get("partition", (0, 0)), faults.get("heal", (0, 0))
    changes = [(w, u) for _t, rid, u, w in obs.get("upstream_changes", []) if rid == "2"]
    reattached = [w for w, u in changes if u == REF_ID and w_cut <= w <= w_heal]
    back = [w for w, u in changes if u == "1" and reattached and w > reattached[0]]
    stops = [(a, b) for a, b in _gaps(obs.get("uncommanded", {}).get("1", []), sc.dt)
             if b - a >= 1.0 and a >= t_cut - 0.5]
    tokens = [(w, k) for _t, rid, k, w in obs.get("tokens", []) if rid == "1" and w >= w_cut]
    gone = [w for w, k in tokens if k == "gone"]
    up = [w for w, k in tokens if k == "up" and gone and w > gone[0]]
    ok = bool(reattached and back and stops and up) and _completed(run)
    conv, text = _converged(run["metrics"])
    stop = f"{stops[0][0]:.2f}-{stops[0][1]:.2f} s (sim)" if stops else "never"
    return Outcome("partition", ok,
                   f"cut {w_heal - w_cut:.1f} s; robot 2 re-attached to the reference "
                   f"{_after(reattached, w_cut)} after the cut, back to robot 1 "
                   f"{_after(back, w_heal)} after the heal; robot 1 safe-stopped {stop}, its "
                   f"token gone {_after(gone, w_cut)} after the cut, back {_after(up, w_heal)} "
                   f"after the heal; at the end {text}{'' if conv else ' (not converged)'}",
                   {"reattached_after": _delay(reattached, w_cut), "back_after_heal":
                    _delay(back, w_heal), "stops": stops, "converged": conv})


def _delay(walls: list[float], since: float) -> float | None:
    return walls[0] - since if walls else None


def _after(walls: list[float], since: float) -> str:
    d = _delay(walls, since)
    return "never" if d is None else f"{d:.2f} s"


def check_router(runs: list[dict[str, Any]], sc: Scenario) -> Outcome:
    """The router of robots 2 and 3 killed, restarted: both tokens go and come back."""
    run, obs = runs[0], runs[0]["observer"]
    faults = _fault_walls(run)
    w_kill, w_start = faults.get("kill_router", (0, 0))[1], faults.get("start_router", (0, 0))[1]
    back: dict[str, tuple[float | None, float | None]] = {}
    for rid in ("2", "3"):
        events = [(w, k) for _t, r, k, w in obs.get("tokens", []) if r == rid and w >= w_kill]
        gone = [w for w, k in events if k == "gone"]
        up = [w for w, k in events if k == "up" and gone and w > gone[0]]
        back[rid] = (_delay(gone, w_kill), _delay(up, w_start))
    reconnected = all(g is not None and u is not None for g, u in back.values())
    conv, text = _converged(run["metrics"])
    ok = reconnected and _completed(run)
    return Outcome("router", ok,
                   f"down {w_start - w_kill:.1f} s; " + "; ".join(
                       f"agent {r} gone {_f(g)} s after the kill, back {_f(u)} s after the "
                       f"restart" for r, (g, u) in back.items())
                   + f"; at the end {text}{'' if conv else ' (not converged)'}",
                   {"tokens": back, "converged": conv})


CHECKS: dict[str, Callable[[list[dict[str, Any]], Scenario], Outcome]] = {
    "converge": check_converge, "loss": check_loss, "partition": check_partition,
    "router": check_router}


def write_loss_figure(outcome: Outcome, path: Path) -> None:
    """Robot 4's error against the loss rate: simulated link model vs kernel loss."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, sim = outcome.data.get("rows", []), outcome.data.get("sim", {})
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for ax, key, label in ((axes[0], "rms_e_l", "RMS e_l [m]"),
                           (axes[1], "settled_max_e_l", "settled max e_l [m]")):
        rates = sorted(sim)
        ax.plot(rates, [sim[r][key] for r in rates], "o-", label="simulated (link model, engine)")
        for proto, style in (("tcp", "s--"), ("udp", "^--")):
            pts = sorted((r["rate"], r[key]) for r in rows
                         if r["proto"] == proto and r[key] is not None)
            if pts:
                ax.plot(*zip(*pts, strict=True), style, label=f"real: nft loss, zenoh {proto}")
        ax.set_xlabel(f"loss on robot {LOSS_ROBOT}'s receive side [%]")
        ax.set_ylabel(f"robot {LOSS_ROBOT} {label}")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Paper scenario 1: simulated link loss vs real kernel loss")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def loss_table(outcome: Outcome) -> str:
    """The loss check's figures as a markdown table (for docs/multihost.md)."""
    rows, sim = outcome.data.get("rows", []), outcome.data.get("sim", {})
    lines = ["| transport | loss | robot 2 sent | robot 4 received | lost | late | stale | "
             "robot 4 RMS e_l [m] (sim) | robot 4 settled max e_l [m] (sim) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = sim.get(r["rate"], {})
        lines.append(f"| {r['proto']} | {r['rate']} % | {r['sent']} | {r['received']} | "
                     f"{r['lost']} | {r['late']} | {r['stale']} | {_f(r['rms_e_l'])} "
                     f"({_f(s.get('rms_e_l'))}) | {_f(r['settled_max_e_l'])} "
                     f"({_f(s.get('settled_max_e_l'))}) |")
    return "\n".join(lines) + "\n"
