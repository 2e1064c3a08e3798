"""Roles and hop composition (Section IV, Fig. 4) on the paper's scenarios."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexform.control.formation import (
    COLUMN,
    LINE,
    RefState,
    apply_hops,
    as_ref,
    column_target,
    line_target,
)
from flexform.control.hierarchy import Role, hop_arrays, max_depth, natural_roles, roles_without
from flexform.control.law import wrap
from flexform.ids import REF_ID
from flexform.scenarios import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


@pytest.fixture(scope="module")
def delta():
    return load_scenario(SCENARIOS / "paper-scenario1-delta.toml").phases[0]


@pytest.fixture(scope="module")
def two_phase():
    return load_scenario(SCENARIOS / "paper-scenario2-delta-to-rectangle.toml").phases


def test_reference_id_is_ref():
    assert REF_ID == "ref"


def test_natural_roles_of_scenario1(delta):
    roles = natural_roles(delta)
    assert roles == {
        "1": Role("1", REF_ID, (), "1"),
        "2": Role("2", "1", ((COLUMN, 2.0),), "2"),
        "3": Role("3", "2", ((LINE, -2.0),), "2"),
        "4": Role("4", "2", ((COLUMN, 2.0),), "4"),
    }, roles
    kinds = {rid: r.kind for rid, r in roles.items()}
    assert kinds == {"1": "formation-leader", "2": "subgroup-leader", "3": "member",
                     "4": "subgroup-leader"}


def test_roles_without_robot2_skip_to_robot1(delta):
    roles = roles_without(delta, {"2"})
    assert roles["3"] == Role("3", "1", ((COLUMN, 2.0), (LINE, -2.0)), "2"), roles["3"]
    assert roles["4"] == Role("4", "1", ((COLUMN, 2.0), (COLUMN, 2.0)), "4"), roles["4"]
    assert roles["1"] == natural_roles(delta)["1"]


def test_roles_without_nothing_lost_are_natural(delta):
    assert roles_without(delta) == natural_roles(delta)
    assert roles_without(delta, {"3"})["4"] == natural_roles(delta)["4"]


def test_roles_without_the_formation_leader(delta):
    roles = roles_without(delta, {"1"})
    assert roles["2"] == Role("2", REF_ID, ((COLUMN, 2.0),), "2")
    assert roles["2"].kind == "subgroup-leader"  # it tracks a point behind the reference
    # robot 1 sits on the reference (no hops), so losing it adds nothing to the chains
    roles = roles_without(delta, {"1", "2"})
    assert roles["3"] == Role("3", REF_ID, ((COLUMN, 2.0), (LINE, -2.0)), "2")
    assert roles["4"] == Role("4", REF_ID, ((COLUMN, 2.0), (COLUMN, 2.0)), "4")


@pytest.mark.parametrize(("v", "omega"), [(0.5, 0.1), (0.5, -0.1), (-0.3, 0.0), (-0.3, 0.2)])
def test_composed_target_equals_target_through_robot2(delta, v, omega):
    """With robot 2 lost, 3 and 4 compose its hop with theirs; the point they get from
    robot 1 equals the one they got from robot 2 sitting on its own point."""
    robot1 = as_ref(1.5, -0.4, 0.8, v, omega)
    natural = natural_roles(delta)
    order = ["3", "4"]
    kinds, params = hop_arrays(roles_without(delta, {"2"}), order, depth=2)
    composed = apply_hops(RefState(*(np.full(2, a) for a in robot1)), kinds, params)

    robot2_point = column_target(robot1, natural["2"].hops[0][1])
    through_2 = [line_target(robot2_point, natural["3"].hops[0][1]),
                 column_target(robot2_point, natural["4"].hops[0][1])]
    for i, rid in enumerate(order):
        got = RefState(*(a[i] for a in composed))
        for name in RefState._fields:
            g, w = float(getattr(got, name)), float(getattr(through_2[i], name))
            diff = abs(float(wrap(g - w))) if name == "theta" else abs(g - w)
            assert diff < 1e-12, f"robot {rid}, v={v} ω={omega}: {name} {g!r} vs {w!r}"


def test_hop_arrays_pad_with_identity_and_reject_too_deep(delta):
    roles = roles_without(delta, {"2"})
    kinds, params = hop_arrays(roles, ["1", "2", "3", "4"], depth=3)
    assert kinds.tolist() == [[LINE, LINE, LINE], [COLUMN, LINE, LINE], [COLUMN, LINE, LINE],
                              [COLUMN, COLUMN, LINE]]
    assert params.tolist() == [[0, 0, 0], [2, 0, 0], [2, -2, 0], [2, 2, 0]]
    with pytest.raises(ValueError, match="robot 3 needs 2 hops"):
        hop_arrays(roles, ["3"], depth=1)


def test_max_depth(delta, two_phase):
    assert max_depth([delta]) == 2  # 3 and 4: two hops each once robot 2 is gone
    assert max_depth(two_phase) == 2  # 4: COLUMN + LINE
    # with every ancestor lost the chain is never longer than max_depth
    for phase in (delta, *two_phase):
        for rid in natural_roles(phase):
            lost = set(natural_roles(phase)) - {rid}
            assert len(roles_without(phase, lost)[rid].hops) <= max_depth([phase]), rid


def test_scenario2_roles_change_with_the_phase(two_phase):
    delta, rectangle = (natural_roles(p) for p in two_phase)
    assert delta["2"] == Role("2", "1", ((LINE, -1.0),), "1")
    assert rectangle["2"] == Role("2", "1", ((LINE, -2.0),), "1")
    assert delta["4"] == Role("4", "3", ((LINE, -2.5),), "3")
    assert rectangle["3"] == Role("3", "1", ((COLUMN, 2.0),), "3")
    lost = roles_without(two_phase[1], {"3"})
    assert lost["4"] == Role("4", "1", ((COLUMN, 2.0), (LINE, -2.0)), "3")
