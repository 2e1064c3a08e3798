"""routes.png names every robot, in a colour of its subgroup, and stays readable
for a long column (issue 27, point 8: column-chain-16's 17 robots had no legend,
repeated colours and overlapping markers)."""

from __future__ import annotations

import colorsys
import itertools

import numpy as np
import pytest

from flexform.engine.simulate import simulate
from flexform.recording.plots import _figure, declutter_labels, draw_routes, robot_colours
from flexform.scenarios import load_scenario, with_duration


def _hue(colour) -> float:
    return colorsys.rgb_to_hsv(*colour[:3])[0]


def test_members_take_their_leaders_hue_and_subgroups_differ() -> None:
    scenario = load_scenario("paper-scenario1-delta")  # subgroups 1 | 2, 3 | 4
    colours = dict(zip(scenario.robot_ids, robot_colours(scenario, scenario.robot_ids),
                       strict=True))
    assert _hue(colours["2"]) == pytest.approx(_hue(colours["3"]), abs=0.02)
    assert colours["2"] != colours["3"]  # a shade of it, not the same colour
    for a, b in (("1", "2"), ("2", "4"), ("1", "4")):
        assert abs(_hue(colours[a]) - _hue(colours[b])) > 0.05, (a, b)


@pytest.fixture(scope="module", params=[60.0, 150.0], ids=["in-the-turns", "whole-run"])
def column_axes(request):
    scenario = load_scenario("column-chain-16")
    result = simulate(with_duration(scenario, request.param))
    fig = _figure((7.5, 6.5))
    ax = fig.add_subplot()
    draw_routes(ax, result)
    declutter_labels(fig)
    fig.canvas.draw()
    return scenario, ax, fig


def test_every_robot_of_a_long_column_is_named_in_its_own_colour(column_axes) -> None:
    scenario, ax, _ = column_axes
    colours = robot_colours(scenario, scenario.robot_ids)
    labels = {t.get_text(): t for t in ax.texts if t.get_text() in scenario.robot_ids}
    assert set(labels) == set(scenario.robot_ids)
    for rid, colour in zip(scenario.robot_ids, colours, strict=True):
        box = labels[rid].get_bbox_patch().get_edgecolor()
        assert np.allclose(box[:3], colour[:3]), rid
    # neighbours down the column (robot 9 and 10) are told apart by colour too
    for a, b in itertools.pairwise(colours):
        assert np.linalg.norm(np.subtract(a[:3], b[:3])) > 0.08


def test_the_labels_of_a_long_column_do_not_overlap(column_axes) -> None:
    scenario, ax, fig = column_axes
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_bbox_patch().get_window_extent(renderer) for t in ax.texts
             if t.get_text() in scenario.robot_ids]
    for a, b in itertools.combinations(boxes, 2):
        assert not a.overlaps(b), (a, b)
