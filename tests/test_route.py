"""Route memory (control/route.py): the column point on the route the leader drove."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexform.analysis.metrics import batch_metrics
from flexform.control.formation import COLUMN, LINE, RefState, column_target
from flexform.control.route import ROUTE_STEP, RouteMemory, leading_columns, route_capacity
from flexform.engine.simulate import simulate
from flexform.faults.noise import MeasurementNoise
from flexform.plant.kinematics import unicycle_step
from flexform.scenarios import Control, load_scenario, with_duration

ROOT = Path(__file__).resolve().parents[1]
SCENARIO1 = ROOT / "scenarios" / "paper-scenario1-delta.toml"
REVERSAL = ROOT / "scenarios" / "turn-reversal-column.toml"
DT = 0.01


def drive(v: float, omegas: list[tuple[float, float]], start=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Poses (ticks, 5) of a leader driving (seconds, ω) legs at speed v."""
    x, y, th = start
    out = []
    for seconds, omega in omegas:
        for _ in range(round(seconds / DT)):
            out.append((x, y, th, v, omega))
            x, y, th = (float(a) for a in unicycle_step(x, y, th, v, omega, DT))
    return np.array(out)


def fed(poses: np.ndarray, capacity: int = 64, keep=None) -> RouteMemory:
    memory = RouteMemory((), capacity)
    for k, pose in enumerate(poses):
        if keep is None or keep[k]:
            memory.record(True, pose)
    return memory


def ref(pose) -> RefState:
    return RefState(*(np.float64(p) for p in pose))


def test_on_a_straight_route_the_point_is_the_papers():
    poses = drive(0.5, [(10.0, 0.0)], start=(1.0, 2.0, 0.7))
    memory = fed(poses)
    held = ref(poses[-1])
    for spacing in (0.3, 2.0, 3.7):
        got, want = memory.point(held, held, spacing), column_target(held, spacing)
        for name, a, b in zip(RefState._fields, got, want, strict=True):
            assert abs(float(a) - float(b)) < 1e-9, (spacing, name, float(a), float(b))


def test_on_a_reversed_turn_the_point_stays_on_the_driven_route():
    # 6 s left, then right: 2 m behind is still on the left arc, where (24) would
    # put it on the right circle; the route memory keeps it on the left arc
    poses = drive(0.5, [(6.0, 0.2), (1.0, -0.2)])
    memory = fed(poses)
    held = ref(poses[-1])
    got = memory.point(held, held, 2.0)
    # the leader drove 0.5 m on the right turn: 1.5 m back on the left arc
    want = ref(drive(0.5, [(6.0 - 1.5 / 0.5, 0.2)])[-1])
    assert np.hypot(float(got.x - want.x), float(got.y - want.y)) < 2e-3
    assert abs(float(got.omega) - 0.2) < 1e-12  # (v, ω) of the route, not the leader's now
    paper = column_target(held, 2.0)
    assert np.hypot(float(paper.x - want.x), float(paper.y - want.y)) > 0.1


def test_before_the_spacing_is_driven_the_point_starts_as_the_papers_and_moves_smoothly():
    poses = drive(0.5, [(8.0, 0.15)])
    memory = RouteMemory((), 64)
    memory.record(True, poses[0])
    held = ref(poses[0])
    first = memory.point(held, held, 3.0)
    want = column_target(held, 3.0)
    assert all(abs(float(a) - float(b)) < 1e-12 for a, b in zip(first, want, strict=True))
    last = first
    for pose in poses[1:]:
        memory.record(True, pose)
        p = memory.point(ref(pose), ref(pose), 3.0)
        jump = np.hypot(float(p.x - last.x), float(p.y - last.y))
        assert jump < 0.5 * DT + 1e-3, jump  # no jump when the recorded route takes over
        last = p


def test_lost_duplicated_and_noisy_messages_keep_the_point_on_the_route():
    poses = drive(0.5, [(10.0, 0.1)])
    rng = np.random.default_rng(3)
    keep = rng.random(len(poses)) > 0.5  # half the messages lost
    twice = np.repeat(poses[keep], 2, axis=0)  # and every other one duplicated
    memory = fed(twice)
    held = ref(poses[keep][-1])
    got = memory.point(held, held, 2.0)
    exact = fed(poses).point(held, held, 2.0)
    assert np.hypot(float(got.x - exact.x), float(got.y - exact.y)) < 1e-3
    noisy = poses.copy()
    noisy[:, :2] += rng.uniform(-0.02, 0.02, size=(len(poses), 2))
    got = fed(noisy).point(held, held, 2.0)
    # 2% position noise: the chords overestimate the arc by about 1%
    assert np.hypot(float(got.x - exact.x), float(got.y - exact.y)) < 0.06


def test_driving_backwards_or_a_new_upstream_forgets_the_route():
    poses = drive(0.5, [(6.0, 0.2)])
    memory = fed(poses)
    back = poses[-1].copy()
    back[3] = -0.3
    memory.record(True, back)
    assert int(memory.count) == 0
    held = ref(back)
    assert all(abs(float(a) - float(b)) < 1e-12
               for a, b in zip(memory.point(held, held, 2.0), column_target(held, 2.0),
                               strict=True))
    memory = fed(poses)
    memory.clear(True)
    assert int(memory.count) == 0


def test_memory_is_bounded_by_arc_length():
    capacity = route_capacity([3.0])
    memory = fed(drive(0.5, [(60.0, 0.1)]), capacity=capacity)
    assert memory.capacity == capacity == int(np.ceil(3.0 / ROUTE_STEP)) + 4
    held = ref(drive(0.5, [(60.0, 0.1)])[-1])
    oldest = memory.point(held, held, 1e6)  # far beyond the memory: the oldest pose's circle
    assert np.isfinite(float(oldest.x))


def test_batched_memory_equals_one_memory_per_element():
    rng = np.random.default_rng(5)
    legs = [drive(0.4 + 0.1 * i, [(3.0, 0.2 * (-1) ** i), (4.0, -0.1)]) for i in range(6)]
    batch = RouteMemory((2, 3), 40)
    singles = [RouteMemory((), 40) for _ in range(6)]
    for k in range(len(legs[0])):
        new = rng.random(6) > 0.3
        msg = np.stack([leg[k] for leg in legs], axis=1).reshape(5, 2, 3)
        batch.record(new.reshape(2, 3), msg)
        for i, one in enumerate(singles):
            one.record(bool(new[i]), legs[i][k])
    held = RefState(*np.stack([leg[-1] for leg in legs], axis=1).reshape(5, 2, 3))
    spacing = np.array([[0.0, 0.5, 1.0], [2.0, 2.5, 9.0]])
    got = batch.point(held, held, spacing)
    for i, one in enumerate(singles):
        h = ref(legs[i][-1])
        want = one.point(h, h, spacing.reshape(-1)[i])
        for a, b in zip(got, want, strict=True):
            assert float(a.reshape(-1)[i]) == pytest.approx(float(b), abs=1e-12)


def test_leading_column_hops_add_up():
    kinds = np.array([[COLUMN, COLUMN, LINE], [LINE, COLUMN, LINE], [LINE, LINE, LINE]])
    params = np.array([[2.0, 3.0, 1.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    spacing, rest_kinds, rest_params = leading_columns(kinds, params)
    assert spacing.tolist() == [5.0, 0.0, 0.0]
    assert rest_kinds.tolist() == [[LINE, LINE, LINE], [LINE, COLUMN, LINE], [LINE] * 3]
    assert rest_params.tolist() == [[0.0, 0.0, 1.0], [1.0, 2.0, 0.0], [0.0] * 3]


def test_straight_segment_route_mode_gives_the_paper_point_in_the_engine():
    scenario = with_duration(load_scenario(SCENARIO1), 20.0).replace(noise=MeasurementNoise())
    runs = {c: simulate(scenario.replace(control=Control(column=c))) for c in ("paper", "route")}
    t = runs["paper"].t
    window = (t >= 18.0) & (t < 20.0)  # 8 s into the forward straight
    for name in ("target_x", "target_y"):
        a, b = (runs[c].data[name][0, window] for c in ("paper", "route"))
        assert np.max(np.abs(a - b)) < 5e-3, (name, np.max(np.abs(a - b)))


@pytest.mark.slow
@pytest.mark.parametrize("predict", [False, True])
def test_route_mode_holds_turn_reversals_where_the_paper_law_does_not(predict):
    scenario = load_scenario(REVERSAL).replace(noise=MeasurementNoise())
    settled = {}
    for column in ("paper", "route"):
        result = simulate(scenario.replace(control=Control(predict=predict, column=column)))
        settled[column] = batch_metrics(result)["settled_max_e_l"][0]
    assert np.max(settled["paper"]) > 1.0, settled["paper"]
    assert np.max(settled["route"]) <= 0.2, settled["route"]


@pytest.mark.parametrize("control", [Control(column="route"), Control(law="l-psi", predict=False)])
def test_control_keys_round_trip(tmp_path, control):
    from flexform.scenarios import to_toml

    scenario = load_scenario(SCENARIO1).replace(control=control)
    path = tmp_path / "s.toml"
    path.write_text(to_toml(scenario), encoding="utf-8")
    assert load_scenario(path).control == control


@pytest.mark.parametrize("table,reason", [
    ('column = "circle"', 'control.column: must be "paper" or "route", got \'circle\''),
    ('law = "pid"', 'control.law: must be "l-psi" or "vector-field", got \'pid\''),
    ('law = "l-psi"\ncolumn = "route"', 'column = "route" needs law = "vector-field"'),
])
def test_bad_control_keys_say_what_is_allowed(tmp_path, table, reason):
    from flexform.scenarios import ScenarioError

    text = SCENARIO1.read_text(encoding="utf-8") + f"\n[control]\n{table}\n"
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert reason in str(err.value) and "control" in str(err.value)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_search_of_a_long_record_finds_what_counting_finds(dtype):
    """A record longer than LINEAR_SEARCH slots is searched from the last answer
    (and by bisection when that is off by more than one pose); the point must be
    the one counting every stored pose gives, bit for bit: through ring wraps,
    forgotten routes, a backward leg, noise, and spacings from 0 to the whole
    record, on a (trials, robots) batch."""
    rng = np.random.default_rng(3)
    shape, capacity = (6, 4), 60
    searched, counted = RouteMemory(shape, capacity, dtype), RouteMemory(shape, capacity, dtype)
    counted._bisect = False  # the plain count over every slot (exact below 256 slots)
    x, y, th = (np.zeros(shape) for _ in range(3))
    v = rng.uniform(0.3, 1.5, shape)
    longest = 0
    for k in range(3000):
        omega = 0.6 * np.sin(0.004 * k + rng.uniform(0, 6, shape))
        x, y, th = unicycle_step(x, y, th, v, omega, DT)
        speed = np.where((k // 700) % 4 == 3, -v, v)  # a backward leg now and then
        msg = np.stack([x + rng.uniform(-0.02, 0.02, shape), y, th, speed, omega]).astype(dtype)
        new = rng.random(shape) < 0.9  # lost messages
        for memory in (searched, counted):
            memory.record(new, msg)
        if k % 500 == 250:
            forget = rng.random(shape) < 0.3
            searched.clear(forget)
            counted.clear(forget)
        held = RefState(*msg)
        source = RefState(*(np.asarray(f + 0.003, dtype=dtype) for f in msg))
        spacing = rng.choice([0.0, 0.35, 1.0, 2.0, 4.5, 5.6], size=shape).astype(dtype)
        a, b = searched.point(held, source, spacing), counted.point(held, source, spacing)
        for field, p, q in zip(RefState._fields, a, b, strict=True):
            assert np.asarray(p).tobytes() == np.asarray(q).tobytes(), (k, field)
        longest = max(longest, int(searched.count.max()))
    assert longest == capacity  # the ring wrapped
