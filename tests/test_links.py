"""Link fault model: counter-based randomness, fault combination, per-message fate,
the lockstep delivery rule and measurement noise (faults/rng.py, faults/links.py)."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from flexform.faults.delivery import DeliveryBuffer, delay_ticks
from flexform.faults.links import Fate, FaultSpecError, LinkFault, LinkModel, decide, link_keys
from flexform.faults.noise import MeasurementNoise
from flexform.faults.rng import stable_id, uniform

SEED = 1234


# ------------------------------------------------------------ flexform.faults.rng

def test_uniform_is_a_pure_function_of_its_inputs():
    a = uniform(SEED, 7, 9, np.arange(1000), 3)
    b = uniform(SEED, 7, 9, np.arange(1000), 3)
    assert np.array_equal(a, b)


def _splitmix_chain(seed: int, *keys: int) -> float:
    """U(seed, keys) as faults/rng.py's docstring defines it, written out on its own
    with SplitMix64's published constants: the state starts as mix(seed + golden),
    each key is mixed in as mix(state ^ (key + golden)), and the top 53 bits of the
    last state are the number."""
    mask, golden = 2**64 - 1, 0x9E3779B97F4A7C15

    def mix(z: int) -> int:  # SplitMix64's finaliser (Steele, Lea & Flood 2014)
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        return z ^ (z >> 31)

    state = mix((seed + golden) & mask)
    for key in keys:
        state = mix(state ^ ((key + golden) & mask))
    return (state >> 11) / 2**53


def test_uniform_is_splitmix64():
    """The numbers every process (agents, engine, replays) must draw: SplitMix64's
    published first output for seed 0 is 0xE220A8397B1DCDAF (the reference
    implementation's test vector), and a chain of keys is the definition above."""
    assert float(uniform(0)) == (0xE220A8397B1DCDAF >> 11) / 2**53
    for seed, *keys in [(1, 2, 3, 4, 5), (2**32 - 1, 0), (7, 2**63, 1)]:
        assert float(uniform(seed, *keys)) == _splitmix_chain(seed, *keys)
        arrays = uniform(np.array([seed]), *(np.array([k], dtype=np.uint64) for k in keys))
        assert float(arrays[0]) == _splitmix_chain(seed, *keys)


def test_uniform_depends_on_every_input():
    base = uniform(SEED, 7, 9, np.arange(1000), 3)
    for other in (uniform(SEED + 1, 7, 9, np.arange(1000), 3),
                  uniform(SEED, 8, 9, np.arange(1000), 3),
                  uniform(SEED, 9, 7, np.arange(1000), 3),  # key order matters
                  uniform(SEED, 7, 9, np.arange(1000), 4)):
        assert np.mean(base == other) < 0.01


def test_uniform_range_and_rough_uniformity():
    u = uniform(SEED, 11, np.arange(200_000)[:, None], np.arange(2))
    assert u.shape == (200_000, 2)
    assert u.min() >= 0.0 and u.max() < 1.0
    counts, _ = np.histogram(u, bins=20, range=(0, 1))
    expected = u.size / 20
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    assert chi2 < 50, f"χ² = {chi2} over 20 bins (19 dof; 50 is p ≈ 1e-4): {counts}"
    assert abs(u.mean() - 0.5) < 0.003 and abs(u.var() - 1 / 12) < 0.002
    # neighbouring sequence numbers and the two channels are uncorrelated
    assert abs(np.corrcoef(u[:-1, 0], u[1:, 0])[0, 1]) < 0.01
    assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.01


def test_uniform_broadcasts_trials_against_links():
    u = uniform(np.array([[1], [2], [3]]), np.arange(5), 0, 17, 1)
    assert u.shape == (3, 5)
    assert len(np.unique(u)) == 15


def test_stable_id_is_crc32_not_salted_hash():
    assert stable_id("ref") == zlib.crc32(b"ref") == 342834851
    assert stable_id("1") == 2212294583
    src, dst = link_keys(["1", "2"], "ref")
    assert src.tolist() == [stable_id("1"), stable_id("2")] and int(dst) == stable_id("ref")


# ------------------------------------------------------------ LinkModel

def one(model: LinkModel, src: str, dst: str, t: float) -> dict[str, float]:
    p = model.params([(src, dst)], t)
    return {name: getattr(p, name)[0].item() for name in p._fields}


def test_no_fault_is_a_perfect_link():
    p = one(LinkModel(), "1", "2", 0.0)
    assert p == {"drop": 0.0, "burst_enter": 0.0, "burst_exit": 1.0, "burst_loss": 1.0,
                 "latency": 0.0, "jitter": 0.0, "duplicate": 0.0, "reorder": 0.0,
                 "reorder_delay": 0.0, "down": False}
    empty = LinkModel().params([], 0.0)
    assert all(len(a) == 0 for a in empty)


def test_two_faults_on_a_link_combine():
    model = LinkModel.from_specs([
        {"link": "1->2", "drop": 0.5, "latency": 0.1, "jitter": 0.01, "duplicate": 0.1,
         "reorder": 0.2, "reorder_delay": 0.05},
        {"link": "*->2", "drop": 0.2, "latency": 0.05, "jitter": 0.02, "duplicate": 0.1,
         "reorder": 0.5, "reorder_delay": 0.03},
    ])
    p = one(model, "1", "2", 1.0)
    assert p["drop"] == pytest.approx(1 - 0.5 * 0.8)  # independent losses
    assert p["latency"] == pytest.approx(0.15)  # latencies add
    assert p["jitter"] == pytest.approx(0.03)
    assert p["duplicate"] == pytest.approx(1 - 0.9 * 0.9)
    assert p["reorder"] == pytest.approx(1 - 0.8 * 0.5)
    assert p["reorder_delay"] == pytest.approx(0.05)
    assert p["down"] is False
    assert model.max_delay == pytest.approx(0.1 + 0.01 + 0.05)
    # only the wildcard fault matches another source
    q = one(model, "3", "2", 1.0)
    assert q["drop"] == pytest.approx(0.2) and q["latency"] == pytest.approx(0.05)
    assert one(model, "2", "1", 1.0)["drop"] == 0.0


def test_down_wins():
    model = LinkModel.from_specs([{"link": "1->2", "drop": 0.1}, {"link": "1->*", "down": True}])
    p = one(model, "1", "2", 0.0)
    assert p["down"] is True and p["drop"] == pytest.approx(0.1)
    fate = decide(model.params([("1", "2")], 0.0), SEED, *link_keys(["1"], ["2"]),
                  np.arange(1000)[:, None], False)
    assert not fate.delivered.any()


def test_schedule_start_and_end_respected():
    model = LinkModel.from_specs([{"link": "*->*", "start": 5, "end": 10, "drop": 0.4}])
    for t, active in ((0.0, False), (4.999, False), (5.0, True), (9.999, True), (10.0, False),
                      (20.0, False)):
        assert one(model, "a", "b", t)["drop"] == (0.4 if active else 0.0), t
        assert model.any_active(t) is active, t


def test_last_burst_model_wins():
    model = LinkModel.from_specs([
        {"burst_enter": 0.1, "burst_exit": 0.3, "burst_loss": 0.9},
        {"drop": 0.1},  # no burst model: does not reset the previous one
        {"burst_enter": 0.2, "burst_exit": 0.4, "burst_loss": 0.5},
    ])
    p = one(model, "1", "2", 0.0)
    assert (p["burst_enter"], p["burst_exit"], p["burst_loss"]) == (0.2, 0.4, 0.5)


def test_with_faults_appends():
    base = LinkModel.from_specs([{"drop": 0.5}])
    more = base.with_faults([LinkFault(drop=0.5)])
    assert len(more.faults) == 2 and one(more, "x", "y", 0)["drop"] == pytest.approx(0.75)
    assert len(base.faults) == 1


# ------------------------------------------------------------ decide()

def fates(spec: dict, n: int = 20_000, seed: int = SEED) -> Fate:
    model = LinkModel.from_specs([spec])
    return decide(model.params([("1", "2")], 0.0), seed, *link_keys(["1"], ["2"]),
                  np.arange(n)[:, None], False)


def test_drop_all_and_none():
    assert not fates({"drop": 1.0}).delivered.any()
    clean = fates({})
    assert clean.delivered.all() and not clean.duplicated.any() and (clean.delay == 0).all()


@pytest.mark.parametrize("drop", [0.05, 0.3, 0.7])
def test_drop_fraction(drop):
    lost = 1.0 - fates({"drop": drop}).delivered.mean()
    sd = math.sqrt(drop * (1 - drop) / 20_000)
    assert abs(lost - drop) < 5 * sd, f"drop={drop}: lost {lost} of 20000 (5σ = {5 * sd})"


def test_decide_deterministic_and_seed_dependent():
    a, b, c = fates({"drop": 0.3}), fates({"drop": 0.3}), fates({"drop": 0.3}, seed=SEED + 1)
    assert np.array_equal(a.delivered, b.delivered)
    assert np.mean(a.delivered == c.delivered) < 0.7  # independent: agree ≈ 0.58


def run_bursts(enter: float, exit_: float, loss: float, links: int = 100, n: int = 2000):
    model = LinkModel.from_specs([{"burst_enter": enter, "burst_exit": exit_,
                                   "burst_loss": loss}])
    names = [(f"r{i}", "ref") for i in range(links)]
    params = model.params(names, 0.0)
    src, dst = link_keys([s for s, _ in names], "ref")
    bad = np.zeros(links, dtype=bool)
    states, delivered = np.empty((n, links), bool), np.empty((n, links), bool)
    for seq in range(n):
        fate = decide(params, SEED, src, dst, seq, bad)
        bad = fate.burst_bad
        states[seq], delivered[seq] = bad, fate.delivered
    return states, delivered


def run_lengths(states: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in each column (runs cut at the ends included)."""
    lengths = []
    for col in states.T:
        padded = np.concatenate(([False], col, [False])).astype(np.int8)
        edges = np.flatnonzero(np.diff(padded))
        lengths.extend(edges[1::2] - edges[0::2])
    return np.array(lengths)


@pytest.mark.parametrize(("enter", "exit_"), [(0.05, 0.25), (0.02, 0.5)])
def test_gilbert_elliott_burst_lengths(enter, exit_):
    states, delivered = run_bursts(enter, exit_, loss=1.0)
    bursts = run_lengths(states)
    mean = bursts.mean()
    assert mean == pytest.approx(1 / exit_, rel=0.06), (
        f"enter={enter} exit={exit_}: mean burst {mean} over {len(bursts)} bursts, "
        f"expected 1/exit = {1 / exit_}")
    stationary = enter / (enter + exit_)
    assert states.mean() == pytest.approx(stationary, rel=0.08)
    assert np.array_equal(~delivered, states)  # burst_loss = 1: lost exactly when bad


def test_gilbert_elliott_partial_loss_in_bad_state():
    states, delivered = run_bursts(0.1, 0.2, loss=0.5)
    lost_when_bad = 1 - delivered[states].mean()
    assert lost_when_bad == pytest.approx(0.5, abs=0.02)
    assert delivered[~states].all()


def test_latency_and_jitter_within_bounds():
    d = fates({"latency": 0.1, "jitter": 0.03}).delay
    assert d.min() >= 0.07 - 1e-12 and d.max() <= 0.13 + 1e-12, (d.min(), d.max())
    assert d.min() < 0.071 and d.max() > 0.129  # the whole range is used
    assert d.mean() == pytest.approx(0.1, abs=0.001)
    # jitter larger than latency: clipped at zero, never negative
    d = fates({"latency": 0.01, "jitter": 0.05}).delay
    assert d.min() == 0.0 and d.max() <= 0.06 + 1e-12
    assert np.mean(d == 0.0) == pytest.approx(0.4, abs=0.02)  # P(U(-1,1) < -0.2)


def test_reorder_and_duplicate():
    f = fates({"reorder": 0.2, "reorder_delay": 0.05, "duplicate": 0.1, "drop": 0.5})
    held = f.delay == pytest.approx(0.05)
    assert np.mean(f.delay == 0.05) == pytest.approx(0.2, abs=0.015), held
    assert set(np.unique(f.delay).tolist()) == {0.0, 0.05}
    assert not (f.duplicated & ~f.delivered).any()  # only a delivered message is duplicated
    assert f.duplicated[f.delivered].mean() == pytest.approx(0.1, abs=0.015)


def test_delay_ticks_rounds_to_nearest():
    assert delay_ticks(np.array([0.0, 0.03, 0.07, 0.004, 0.006]), 0.01).tolist() == [0, 3, 7, 0, 1]


# ------------------------------------------------------------ DeliveryBuffer

DT = 0.01


def fate_of(delay_ticks_: int | None, shape=()) -> Fate:
    """A message's fate with the delay in ticks; None: dropped."""
    delivered = delay_ticks_ is not None
    return Fate(np.full(shape, delivered), np.full(shape, (delay_ticks_ or 0) * DT),
                np.zeros(shape, bool), np.zeros(shape, bool))


def drive(delays: list[int | None], ticks: int, horizon: int = 16):
    """The engine's loop: at tick k record message k-1, then ask for arrivals at k.
    Returns, per tick, (newest used or -1, arrived, late)."""
    buf = DeliveryBuffer((), horizon)
    held = np.array(-1)
    log = []
    for k in range(ticks):
        if 1 <= k <= len(delays):
            buf.record(k - 1, fate_of(delays[k - 1]), DT)
        arr = buf.arrivals(k, held)
        log.append((int(arr.newest), int(arr.arrived), int(arr.late)))
        if arr.newest >= 0:
            held = arr.newest
    return log


def test_zero_delay_message_j_used_at_tick_j_plus_1():
    log = drive([0] * 10, 11)
    assert log[0] == (-1, 0, 0)
    assert log[1:] == [(j, 1, 0) for j in range(10)], log


@pytest.mark.parametrize("d", [1, 3, 7])
def test_delay_d_ticks_due_at_j_plus_d_plus_1(d):
    log = drive([d] * 10, 10 + d + 1)
    used = {k: n for k, (n, _, _) in enumerate(log) if n >= 0}
    assert used == {j + d + 1: j for j in range(10)}, (d, log)


def test_newest_wins_older_arrivals_are_late():
    # message 0 is held up 3 ticks: due at 4, together with message 3
    log = drive([3, 0, 0, 0, 0], 7)
    assert log[1] == (-1, 0, 0)
    assert log[2] == (1, 1, 0) and log[3] == (2, 1, 0)
    assert log[4] == (3, 2, 1), log  # 0 and 3 arrive; 3 is used, 0 is late
    # message 0 arrives after everything newer: unusable and late
    log = drive([6, 0, 0, 0, 0, 0, 0, 0], 9)
    assert log[7] == (6, 2, 1), log
    # two newer messages due on the same tick: the newest one is used
    log = drive([1, 0], 3)
    assert log[2] == (1, 2, 1), log


def test_dropped_and_unsent_messages_never_arrive():
    log = drive([0, None, 0], 5)
    assert log[1] == (0, 1, 0) and log[2] == (-1, 0, 0) and log[3] == (2, 1, 0), log
    buf = DeliveryBuffer((), 8)
    buf.record(0, fate_of(0), DT, sent=False)
    assert int(buf.arrivals(1, np.array(-1)).newest) == -1


def test_reset_forgets_only_masked_links():
    buf = DeliveryBuffer((2,), 8)
    buf.record(0, fate_of(2, (2,)), DT)
    buf.record(1, fate_of(2, (2,)), DT)
    buf.reset(np.array([True, False]))
    arr = buf.arrivals(3, np.array([-1, -1]))
    assert arr.newest.tolist() == [-1, 0] and arr.arrived.tolist() == [0, 1]
    buf.reset()
    arr = buf.arrivals(4, np.array([-1, -1]))
    assert arr.newest.tolist() == [-1, -1] and arr.arrived.tolist() == [0, 0]


def test_buffer_vectorized_per_link_delays():
    buf = DeliveryBuffer((2, 3), 8)
    delays = np.array([[0, 1, 2], [3, 0, 5]])
    fate = Fate(np.ones((2, 3), bool), delays * DT, np.zeros((2, 3), bool), np.zeros((2, 3), bool))
    buf.record(0, fate, DT)
    held = np.full((2, 3), -1)
    for k in range(1, 8):
        arr = buf.arrivals(k, held)
        assert np.array_equal(arr.newest == 0, delays + 1 == k), (k, arr.newest)
        held = np.where(arr.newest >= 0, arr.newest, held)


# ------------------------------------------------------------ LinkFault.from_dict

@pytest.mark.parametrize(("spec", "field"), [
    ({"dorp": 0.1}, "dorp"),
    ({"drop": 0.1, "latncy": 0.2}, "latncy"),
    ({"drop": 1.5}, "drop"),
    ({"drop": -0.1}, "drop"),
    ({"drop": "0.1"}, "drop"),
    ({"drop": True}, "drop"),
    ({"drop": float("nan")}, "drop"),
    ({"burst_enter": 2}, "burst_enter"),
    ({"burst_exit": -1}, "burst_exit"),
    ({"burst_loss": 1.01}, "burst_loss"),
    ({"duplicate": 3}, "duplicate"),
    ({"reorder": -0.5}, "reorder"),
    ({"latency": -0.1}, "latency"),
    ({"jitter": -1}, "jitter"),
    ({"reorder_delay": "x"}, "reorder_delay"),
    ({"start": -1}, "start"),
    ({"start": 5, "end": 2}, "end"),
    ({"start": 5, "end": 5}, "end"),
    ({"down": "yes"}, "down"),
    ({"down": 1}, "down"),
    ({"link": "1-2"}, "link"),
    ({"link": "->2"}, "link"),
    ({"link": "1->"}, "link"),
])
def test_from_dict_rejects_with_the_field_named(spec, field):
    with pytest.raises(FaultSpecError) as err:
        LinkFault.from_dict(spec)
    assert str(err.value).startswith(f"{field}:"), f"{spec}: message {str(err.value)!r}"
    assert isinstance(err.value, ValueError)


@pytest.mark.parametrize("link", [12, None, ["1", "2"]])
def test_from_dict_rejects_non_string_link_with_the_field_named(link):
    with pytest.raises(FaultSpecError, match=r"^link:"):
        LinkFault.from_dict({"link": link})


def test_from_dict_rejects_non_tables():
    with pytest.raises(FaultSpecError, match="must be a table"):
        LinkFault.from_dict([("drop", 0.1)])


def test_from_dict_accepts_ints_and_round_trips():
    f = LinkFault.from_dict({"link": " 1 -> 2 ", "drop": 1, "latency": 0, "start": 2, "end": 4})
    assert f.drop == 1.0 and isinstance(f.drop, float) and isinstance(f.latency, float)
    assert (f.source, f.destination) == ("1", "2")
    assert f.matches("1", "2") and not f.matches("2", "1")
    assert LinkFault.from_dict(f.to_dict()) == f
    open_ended = LinkFault(drop=0.2)
    assert "end" not in open_ended.to_dict()
    assert LinkFault.from_dict(open_ended.to_dict()) == open_ended


# ------------------------------------------------------------ measurement noise

def test_measurement_noise_bounds_components_and_determinism():
    noise = MeasurementNoise(position=0.02, velocity=0.02)
    seq = np.arange(20_000)
    x, y, th, v, w = noise.sample(SEED, stable_id("1"), stable_id("2"), seq)
    for name, comp in (("x", x), ("y", y), ("v", v)):
        assert np.abs(comp).max() <= 0.02, name
        assert np.abs(comp).max() > 0.0199, name  # uniform over the whole range
        assert abs(comp.mean()) < 0.02 * 0.03, name  # zero mean
    assert not th.any() and not w.any()  # no heading or angular noise configured
    assert abs(np.corrcoef(x, y)[0, 1]) < 0.03 and abs(np.corrcoef(x, v)[0, 1]) < 0.03
    again = noise.sample(SEED, stable_id("1"), stable_id("2"), seq)
    assert all(np.array_equal(a, b) for a, b in zip((x, y, th, v, w), again, strict=True))


def test_measurement_noise_rejects_bad_amplitudes():
    with pytest.raises(FaultSpecError, match=r"^position:"):
        MeasurementNoise(position=-0.1)
    with pytest.raises(FaultSpecError, match=r"^heading:"):
        MeasurementNoise(heading="big")
