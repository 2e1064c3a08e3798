"""flexform: hierarchical vector-field formation control (Kwon & Chwa, T-RO 2012).

The public API (README, "Use as a library")::

    import flexform
    sc = flexform.load_scenario("paper-scenario1-delta")    # a shipped name, a file or a dict
    sc = flexform.with_values(sc, {"noise.position": 0.05}) # change keys, validated again
    run = flexform.simulate(sc, seeds=range(8))            # the engine, 8 seeds in one batch
    run.verdict.text, run.metrics(0)["robots"]["4"]        # the verdict and the metrics
    swarm = flexform.run_swarm(sc, "runs/lib")             # the same scenario as real processes
    flexform.track(0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.0, sc.gains)  # the law, one robot

Names are imported on first use (PEP 562), so ``import flexform`` costs
almost nothing and ``flexform.simulate`` costs numpy and msgspec only.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "load_scenario": "flexform.api",
    "simulate": "flexform.api",
    "run_swarm": "flexform.api",
    "Run": "flexform.api",
    "Scenario": "flexform.scenarios.types",
    "ScenarioError": "flexform.scenarios.types",
    "parse_scenario": "flexform.scenarios.parse",
    "with_values": "flexform.scenarios.edit",
    "with_duration": "flexform.scenarios.edit",
    "scenario_table": "flexform.scenarios.edit",
    "shipped_names": "flexform.scenarios.shipped",
    "Verdict": "flexform.analysis.verdict",
    "Gains": "flexform.control.params",
    "Tracking": "flexform.control.law",
    "track": "flexform.control.law",
    "unicycle_step": "flexform.plant.kinematics",
    "UsageError": "flexform.errors",
}

__all__ = [  # the names of _EXPORTS, and the version
    "Gains", "Run", "Scenario", "ScenarioError", "Tracking", "UsageError", "Verdict",
    "__version__", "load_scenario", "parse_scenario", "run_swarm", "scenario_table",
    "shipped_names", "simulate", "track", "unicycle_step", "with_duration", "with_values",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ imports them
    from flexform.analysis.verdict import Verdict
    from flexform.api import Run, load_scenario, run_swarm, simulate
    from flexform.control.law import Tracking, track
    from flexform.control.params import Gains
    from flexform.errors import UsageError
    from flexform.plant.kinematics import unicycle_step
    from flexform.scenarios.edit import scenario_table, with_duration, with_values
    from flexform.scenarios.parse import parse_scenario
    from flexform.scenarios.shipped import shipped_names
    from flexform.scenarios.types import Scenario, ScenarioError


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'flexform' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value  # once: the next access is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
