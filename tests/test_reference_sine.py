"""The sine ω reference segment kind: parsed, validated (Remark 2), written back,
and sampled by scenarios/reference.py, the one source of the engine and the supervisor."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexform.scenarios import ScenarioError, load_scenario, parse_scenario, read_toml, to_toml
from flexform.scenarios.omega import OmegaProfile
from flexform.scenarios.reference import build_reference

ROOT = Path(__file__).resolve().parents[1]
SINE = ROOT / "scenarios" / "paper-scenario1-sine.toml"


def _raw(**omega) -> dict:
    raw = read_toml(SINE)
    raw["reference"]["segments"][0]["omega"] = omega
    return raw


def test_the_sine_scenario_reads_and_samples_a_sine():
    sc = load_scenario(SINE)
    (seg,) = sc.segments
    assert seg.omega == OmegaProfile(sin=0.1, period=20.0)
    ref = build_reference(sc)
    np.testing.assert_allclose(ref.omega, 0.1 * np.sin(2 * np.pi * ref.t / 20.0), atol=1e-15)
    assert np.all(ref.v == 0.5)
    # the heading integrates ω: θ(t) = θ0 + a T / (2π) (1 - cos(2π t / T)), to O(dt)
    expected = 0.1 * 20.0 / (2 * np.pi) * (1 - np.cos(2 * np.pi * ref.t / 20.0))
    np.testing.assert_allclose(ref.theta, expected, atol=2e-3)
    assert sc.change_times() == []  # no step: the curvature changes all the time


def test_a_sine_scenario_writes_back_equal():
    sc = load_scenario(SINE)
    again = parse_scenario(__import__("tomllib").loads(to_toml(sc)), sc.path)
    assert again == sc


@pytest.mark.parametrize(("omega", "field", "reason"), [
    ({"sin": 0.1}, "period", "missing"),
    ({"period": 20.0}, "sin", "missing"),
    ({"sin": 0.1, "period": 0.0}, "period", "must be in"),
    ({"sin": math.inf, "period": 20.0}, "sin", "finite"),
    ({"sin": 0.1, "period": 20.0, "phase": 1.0}, "phase", "unknown"),
])
def test_bad_sine_fields_are_one_line_errors(omega, field, reason):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_raw(**omega), "s.toml")
    text = str(err.value)
    assert len(text.splitlines()) == 1
    assert f"reference.segments[0].omega.{field}" in text and reason in text, text


def test_remark_2_sees_the_sine_peak():
    # 0.5 m/s at |ω| 0.3 rad/s: radius 1.67 m, the 2 m member would reverse
    with pytest.raises(ScenarioError, match=r"members\[0\]\.offset.*Remark 2"):
        parse_scenario(_raw(sin=0.3, period=20.0), "s.toml")
    parse_scenario(_raw(sin=0.2, period=20.0), "s.toml")  # radius 2.5 m: fine


def _cut(raw: dict, duration: float) -> dict:
    raw = {**raw, "duration": duration}
    raw["reference"] = {**raw["reference"], "segments": [
        {**raw["reference"]["segments"][0], "until": duration}]}
    return raw


def test_remark_2_checks_the_peak_between_the_ends():
    raw = _raw(sin=0.3, period=40.0)  # |ω| peaks at t = 10 s: radius 1.67 m < 2 m
    parse_scenario(_cut(raw, 6.0), "s.toml")  # over [0, 6] |ω| <= 0.243: radius 2.06 m
    # over [0, 17] both ends are below the limit (ω = 0 and 0.136), the peak is not
    prof = OmegaProfile(sin=0.3, period=40.0)
    assert max(abs(prof(0.0)), abs(prof(17.0))) < 0.25
    with pytest.raises(ScenarioError, match="Remark 2"):
        parse_scenario(_cut(raw, 17.0), "s.toml")


@settings(max_examples=200, deadline=None)
@given(a=st.floats(-2, 2), period=st.floats(0.5, 50), lo=st.floats(0, 100),
       span=st.floats(0, 60))
def test_sine_max_abs_is_the_largest_value_on_the_interval(a, period, lo, span):
    prof = OmegaProfile(sin=a, period=period)
    t = np.linspace(lo, lo + span, 20001)
    sampled = float(np.max(np.abs(a * np.sin(2 * np.pi * t / period))))
    bound = prof.max_abs(lo, lo + span)
    assert bound >= sampled - 1e-12
    step = 2 * np.pi * abs(a) / period * (span / 20000)  # the sampling's worst miss
    assert bound <= sampled + step + 1e-12
