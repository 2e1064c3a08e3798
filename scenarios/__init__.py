"""The scenario format and the shipped scenarios.

A scenario file's values (types; the formation's phases, the gains, the link
and process faults are the types of control/ and faults/ they configure),
reading and validation (parse), writing (write), the formation reference it
describes (reference), and live changes to it (live). The TOML files beside
this module are the shipped scenarios (``flexform.scenarios.shipped``).

The names every other module uses are imported here, so ``from flexform.scenarios
import Scenario, load_scenario`` is the one way in.
"""

from flexform.control.hierarchy import Member, Phase, Subgroup
from flexform.control.params import Control
from flexform.faults.process import PROCESS_ACTIONS, ProcessFault
from flexform.scenarios.edit import scenario_table, set_value, with_duration, with_values
from flexform.scenarios.omega import OmegaProfile
from flexform.scenarios.parse import (
    MAX_DURATION,
    check_phase_radius,
    load_scenario,
    parse_phase,
    parse_scenario,
    tightest_radius,
    widest_offset,
)
from flexform.scenarios.reader import TableReader, bounds_text, read_toml
from flexform.scenarios.types import (
    LIMIT_FIELDS,
    Limits,
    Robot,
    Scenario,
    ScenarioError,
    ScenarioMismatchError,
    Segment,
)
from flexform.scenarios.write import (
    check_start_plan,
    phase_to_dict,
    scenario_digest,
    start_plan_args,
    to_toml,
)

__all__ = [
    "LIMIT_FIELDS",
    "MAX_DURATION",
    "PROCESS_ACTIONS",
    "Control",
    "Limits",
    "Member",
    "OmegaProfile",
    "Phase",
    "ProcessFault",
    "Robot",
    "Scenario",
    "ScenarioError",
    "ScenarioMismatchError",
    "Segment",
    "Subgroup",
    "TableReader",
    "bounds_text",
    "check_phase_radius",
    "check_start_plan",
    "load_scenario",
    "parse_phase",
    "parse_scenario",
    "phase_to_dict",
    "read_toml",
    "scenario_digest",
    "scenario_table",
    "set_value",
    "start_plan_args",
    "tightest_radius",
    "to_toml",
    "widest_offset",
    "with_duration",
    "with_values",
]
