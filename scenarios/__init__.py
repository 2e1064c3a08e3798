"""The scenario format and the shipped scenarios.

A scenario file's tables, declared once as Records (types; the formation's
phases, the gains, the link and process faults are the types of control/ and
faults/ they configure), the rules across their fields (rules), reading
(parse), writing (write), changing (edit), the formation reference it
describes (reference), and live changes to it (live). The TOML files beside
this module are the shipped scenarios (``flexform.scenarios.shipped``).

The names every other module uses are imported here, so ``from flexform.scenarios
import Scenario, load_scenario`` is the one way in.
"""

from flexform.control.hierarchy import Formation, Member, Phase, Subgroup
from flexform.control.params import Control
from flexform.faults.process import PROCESS_ACTIONS, ProcessFault
from flexform.scenarios.edit import scenario_table, set_value, with_duration, with_values
from flexform.scenarios.omega import OmegaProfile
from flexform.scenarios.parse import load_scenario, parse_phase, parse_scenario, read_toml
from flexform.scenarios.rules import (
    check_phase_radius,
    check_scenario,
    check_subgroups,
    tightest_radius,
    widest_offset,
)
from flexform.scenarios.shipped import header_comment
from flexform.scenarios.types import (
    LIMIT_FIELDS,
    MAX_DURATION,
    MAX_SEED,
    Faults,
    Limits,
    ReferencePlan,
    Robot,
    Scenario,
    ScenarioError,
    ScenarioMismatchError,
    ScenarioTable,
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
    "MAX_SEED",
    "PROCESS_ACTIONS",
    "Control",
    "Faults",
    "Formation",
    "Limits",
    "Member",
    "OmegaProfile",
    "Phase",
    "ProcessFault",
    "ReferencePlan",
    "Robot",
    "Scenario",
    "ScenarioError",
    "ScenarioMismatchError",
    "ScenarioTable",
    "Segment",
    "Subgroup",
    "check_phase_radius",
    "check_scenario",
    "check_start_plan",
    "check_subgroups",
    "header_comment",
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
