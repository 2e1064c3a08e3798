"""Scenario files: the values (types), reading and validation (parse), writing (write).

The names every other module uses are imported here, so ``from model.scenario
import Scenario, load_scenario`` is the one way in.
"""

from model.scenario.parse import (
    MAX_DURATION,
    check_phase_radius,
    load_scenario,
    parse_phase,
    parse_scenario,
    tightest_radius,
    widest_offset,
    with_duration,
)
from model.scenario.reader import TableReader, bounds_text, read_toml
from model.scenario.types import (
    LIMIT_FIELDS,
    PROCESS_ACTIONS,
    Control,
    Limits,
    Member,
    OmegaProfile,
    Phase,
    ProcessFault,
    Robot,
    Scenario,
    ScenarioError,
    ScenarioMismatchError,
    Segment,
    Subgroup,
)
from model.scenario.write import (
    check_start_plan,
    phase_to_dict,
    scenario_digest,
    start_plan_args,
    to_toml,
)

__all__ = [
    "LIMIT_FIELDS", "MAX_DURATION", "PROCESS_ACTIONS", "Control", "Limits", "Member",
    "OmegaProfile", "Phase", "ProcessFault", "Robot", "Scenario", "ScenarioError",
    "ScenarioMismatchError", "Segment", "Subgroup", "TableReader", "bounds_text",
    "check_phase_radius", "check_start_plan", "load_scenario", "parse_phase", "parse_scenario",
    "phase_to_dict", "read_toml", "scenario_digest", "start_plan_args", "tightest_radius",
    "to_toml", "widest_offset", "with_duration",
]
