"""The public API: scenarios in, runs out, in the engine or as a local swarm.

Everything here is re-exported by ``flexform/__init__.py``; a notebook needs
nothing else::

    import flexform
    sc = flexform.load_scenario("paper-scenario1-delta")
    run = flexform.simulate(sc)
    print(run.verdict.text)

Importing it costs numpy and msgspec only: Zenoh (a swarm), Rerun and
matplotlib (files and figures) are imported by the calls that need them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from flexform.analysis.metrics import compute_metrics
from flexform.analysis.result import SAFETY_FIELDS, TRAJECTORY_FIELDS, EngineResult
from flexform.analysis.verdict import Verdict, judge
from flexform.engine.simulate import simulate as _simulate
from flexform.scenarios import Scenario, parse_scenario
from flexform.scenarios import load_scenario as _load_file


def load_scenario(source: str | Path | Mapping[str, Any]) -> Scenario:
    """A validated scenario from a file, a shipped scenario's name
    (:func:`flexform.scenarios.shipped.shipped_names`), or a dict laid out as a
    scenario file (scenarios/README.md). Errors are :class:`flexform.ScenarioError`
    with one line naming the key."""
    if isinstance(source, Mapping):
        return parse_scenario(source, "<dict>")
    return _load_file(source)


@dataclass(frozen=True)
class Run:
    """What a run recorded: every robot's samples at every tick, for each trial.

    ``data[field]`` has shape (trials, ticks, robots) for each of
    :data:`~flexform.analysis.result.TRAJECTORY_FIELDS` (x, y, theta, v, omega,
    target_x, target_y, target_theta, e_l, e_theta, e_r), and ``correction`` (the
    safety filter's change of the command [m/s]) when the filter ran; ``t`` has
    shape (ticks,); a batch of seeds is one run of several trials.
    """

    result: EngineResult
    time_mode: str = "lockstep"  #: whose tolerance the verdict uses
    out: Path | None = None  #: the folder a swarm run wrote its files to
    _metrics: dict[int, dict[str, Any]] = field(default_factory=dict, repr=False,
                                                compare=False)

    @property
    def scenario(self) -> Scenario:
        return self.result.scenario

    @property
    def seeds(self) -> list[int]:
        return [int(s) for s in self.result.seeds]

    @property
    def ids(self) -> tuple[str, ...]:
        """Robot ids, in the order of the robots axis."""
        return self.result.ids

    @property
    def t(self) -> np.ndarray:
        return self.result.t

    @property
    def data(self) -> dict[str, np.ndarray]:
        return self.result.data

    @property
    def counters(self) -> dict[str, np.ndarray]:
        """Receive-side counters (received, dropped, late, ...), each (trials, robots)."""
        return self.result.counters

    def metrics(self, trial: int = 0) -> dict[str, Any]:
        """The metrics of one trial, as metrics.json holds them: ``robots[id]`` has
        max_e_l, rms_e_l, settled_max_e_l, settled_max_e_theta, settle_times, ...
        (analysis/metrics.py)."""
        if trial not in self._metrics:
            self._metrics[trial] = compute_metrics(self.result, trial)
        return self._metrics[trial]

    @cached_property
    def verdict(self) -> Verdict:
        """Converged or not, worst over the trials, as ``flexform sim`` judges it."""
        trials = [self.metrics(b) for b in range(len(self.seeds))]
        return judge(trials, self.ids, self.time_mode)

    @property
    def converged(self) -> bool | None:
        """True or False; None when the run is too short to judge."""
        return self.verdict.converged

    def to_pandas(self) -> Any:
        """The trajectory as a long pandas DataFrame: one row per (trial, tick, robot),
        columns trial, seed, t, robot and the recorded fields (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Run.to_pandas needs pandas: pip install pandas") from None
        trials, ticks, robots = self.data["e_l"].shape
        columns: dict[str, Any] = {
            "trial": np.repeat(np.arange(trials), ticks * robots),
            "seed": np.repeat(np.asarray(self.seeds), ticks * robots),
            "t": np.tile(np.repeat(self.t, robots), trials),
            "robot": np.tile(np.asarray(self.ids, dtype=object), trials * ticks),
        }
        for name in (*TRAJECTORY_FIELDS, *SAFETY_FIELDS):
            if name in self.data:
                columns[name] = self.data[name].reshape(-1)
        return pd.DataFrame(columns)

    def write(self, out: str | Path, trial: int = 0) -> dict[str, Path]:
        """trajectory.csv, metrics.json, routes.png and errors.png of ``trial`` into
        ``out``, as ``flexform sim`` writes them (needs matplotlib)."""
        from flexform.recording.files import write_run
        return write_run(self.result, out, trial)


def simulate(scenario: Scenario | str | Path | Mapping[str, Any],
             seeds: int | Iterable[int] | None = None, *, dtype: Any = np.float64,
             progress: Callable[[int, int], None] | None = None) -> Run:
    """Run ``scenario`` in the in-process engine: once with its own seed, or once per
    seed of ``seeds``, all seeds as one batch. ``dtype`` np.float32 is faster for
    large batches. ``progress(done_ticks, total_ticks)`` is called about every 1 %."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    chosen = None if seeds is None else ([int(seeds)] if isinstance(seeds, int | np.integer)
                                          else [int(s) for s in seeds])
    return Run(_simulate(sc, chosen, dtype=dtype, progress=progress))


def run_swarm(scenario: Scenario | str | Path | Mapping[str, Any], out: str | Path | None = None,
              *, time_mode: str = "lockstep", quiet: bool = True, **options: Any) -> Run:
    """Run ``scenario`` as a local swarm: a Zenoh router, the sim-world, one OS process
    per robot and the supervisor, as ``flexform up`` does; the files go to ``out``
    (a temporary folder if None). ``options``: those of
    :func:`flexform.launcher.local.run_swarm` (swarm, secure, mesh, low_latency, ...).
    In lockstep the result equals :func:`simulate`'s for the same seed, bit for bit."""
    from flexform.launcher.local import run_swarm as _run_swarm  # Zenoh: only when asked

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    folder = None if out is None else Path(out)
    result = _run_swarm(sc, time_mode, folder, quiet, **options)
    return Run(result, time_mode, folder)
