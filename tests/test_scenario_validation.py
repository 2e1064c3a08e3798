"""Every validation rule of scenarios/, one case each, with the message a user gets.

Each case breaks a valid scenario in one way, writes it as TOML and loads
it: the error is a single line, the file, the key's path and the reason
(the bound or the rule, and the value given), exactly as listed here.
A few cases also go through the command line: exit status 2, one line on
stderr, no traceback.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from flexform.cli.main import main
from flexform.scenarios import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def toml_value(value) -> str:
    """A value as inline TOML (enough for scenario files)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(value)


def to_toml(raw: dict) -> str:
    return "".join(f"{json.dumps(k)} = {toml_value(v)}\n" for k, v in raw.items())


def base() -> dict:
    """A valid scenario: 4 robots, a delta then a line, two reference segments."""
    return {
        "name": "valid",
        "duration": 20.0,
        "dt": 0.01,
        "seed": 3,
        "robots": [{"id": "a", "start": [0.0, 0.0, 0.0]}, {"id": "b", "start": [-2.0, 0.0, 0.0]},
                   {"id": "c", "start": [-2.0, -2.0, 0.0]}, {"id": "d", "start": [-4.0, 0, 0]}],
        "reference": {"start": [0.0, 0.0, 0.0],
                      "segments": [{"until": 10.0, "v": 0.5, "omega": 0.1},
                                   {"until": 20.0, "v": 0.5,
                                    "omega": {"tanh": 0.1, "t0": 15.0}}]},
        "phases": [
            {"name": "delta", "start": 0.0, "subgroups": [
                {"leader": "a"},
                {"leader": "b", "follows": "a", "spacing": 2.0,
                 "members": [{"robot": "c", "offset": -2.0}]},
                {"leader": "d", "follows": "b", "spacing": 2.0}]},
            {"name": "line", "start": 8.0, "subgroups": [
                {"leader": "a", "members": [{"robot": "b", "offset": 1.0},
                                            {"robot": "c", "offset": -1.0}]},
                {"leader": "d", "follows": "a", "spacing": 2.0}]},
        ],
        "noise": {"position": 0.02, "velocity": 0.02},
        "gains": {"k_d": 1.5, "k_l": 1.5},
        "limits": {"v_max": 2.0, "omega_max": 3.0},
        "control": {"predict": True},
        "faults": {"links": [{"link": "a->b", "drop": 0.1, "start": 1.0, "end": 2.0}],
                   "process": [{"action": "kill", "target": "d", "at": 5.0, "duration": 1.0}]},
    }


def edit(fn: Callable[[dict], object]) -> Callable[[], dict]:
    def make() -> dict:
        raw = copy.deepcopy(base())
        fn(raw)
        return raw
    return make


def setter(path: str, value) -> Callable[[], dict]:
    """Set raw[path] (dotted, with [i] indices) to value; value None deletes it."""
    def fn(raw: dict) -> None:
        parts = path.replace("[", ".[").split(".")
        node = raw
        for part in parts[:-1]:
            node = node[int(part[1:-1])] if part.startswith("[") else node[part]
        last = parts[-1]
        key = int(last[1:-1]) if last.startswith("[") else last
        if value is _DELETE:
            del node[key]
        else:
            node[key] = value
    return edit(fn)


_DELETE = object()
SG0 = "phases[0].subgroups"

# (case id, broken scenario, the message after "FILE: ": the key's path, then the reason)
CASES: list[tuple[str, Callable[[], dict], str]] = [
    # top level
    ("unknown top field", setter("colour", "red"),
     "colour: unknown field (allowed: control, description, dt, duration, faults, gains, "
     "limits, name, noise, phases, plant, reference, robots, safety, seed, world)"),
    ("duration missing", setter("duration", _DELETE), "duration: missing (a number)"),
    ("duration not a number", setter("duration", "long"), "duration: must be a number, got 'long'"),
    ("duration infinite", setter("duration", math.inf),
     "duration: must be a finite number > 0 and at most 100000 s, got inf"),
    ("duration nan", setter("duration", math.nan),
     "duration: must be a finite number > 0 and at most 100000 s, got nan"),
    ("duration negative", setter("duration", -5.0),
     "duration: must be > 0 and at most 100000 s, got -5"),
    ("duration zero", setter("duration", 0.0), "duration: must be > 0 and at most 100000 s, got 0"),
    ("duration too long", setter("duration", 1e6),
     "duration: must be > 0 and at most 100000 s, got 1e+06"),
    ("dt zero", setter("dt", 0.0), "dt: must be > 0 and at most 1 s, got 0"),
    ("dt too large", setter("dt", 2.0), "dt: must be > 0 and at most 1 s, got 2"),
    ("dt above duration", edit(lambda r: r.update(duration=0.5, dt=0.8)),
     "dt: must not exceed duration (0.5)"),
    ("seed negative", setter("seed", -1), "seed: must be in [0, 4294967295], got -1"),
    ("seed fractional", setter("seed", 1.5), "seed: must be a whole number, got 1.5"),
    ("seed too large", setter("seed", 2**33), "seed: must be in [0, 4294967295], got 8589934592"),
    ("name not a string", setter("name", 3), "name: must be a string, got 3"),
    # robots
    ("robots missing", setter("robots", _DELETE), "robots: missing (an array of tables)"),
    ("robots not an array", setter("robots", 4), "robots: must be an array of tables, got 4"),
    ("robots empty", setter("robots", []), "robots: needs at least 1 [[robots]] table, got 0"),
    ("robot not a table", setter("robots[1]", 7), "robots[1]: must be a table, got 7"),
    ("robot unknown field", setter("robots[0].colour", "red"),
     "robots[0].colour: unknown field (allowed: id, ros, start)"),
    ("robot id invalid", setter("robots[0].id", "a b"),
     "robots[0].id: must be a robot id of 1-64 characters of [A-Za-z0-9_-], not a reserved id "
     "(agent, ref, router, supervisor, world), got 'a b'"),
    ("robot id reserved", setter("robots[0].id", "ref"),
     "robots[0].id: must be a robot id of 1-64 characters of [A-Za-z0-9_-], not a reserved id "
     "(agent, ref, router, supervisor, world), got 'ref'"),
    ("robot id missing", setter("robots[0].id", _DELETE),
     "robots[0].id: missing (a robot id of 1-64 characters of [A-Za-z0-9_-], not a reserved "
     "id (agent, ref, router, supervisor, world))"),
    ("robot id duplicate", setter("robots[2].id", "a"), "robots[2].id: duplicate robot id 'a'"),
    ("start wrong length", setter("robots[1].start", [1.0, 2.0]),
     "robots[1].start: must be [x, y, theta] (m, m, rad), got [1.0, 2.0]"),
    ("start non-finite", setter("robots[1].start", [1.0, math.inf, 0.0]),
     "robots[1].start[1]: must be a finite number in [-1e+06, 1e+06] m, got inf"),
    ("start not numbers", setter("robots[1].start", [1.0, "y", 0.0]),
     "robots[1].start[1]: must be a number, got 'y'"),
    # reference
    ("reference unknown field", setter("reference.colour", 1),
     "reference.colour: unknown field (allowed: segments, start)"),
    ("reference not a table", setter("reference", 3), "reference: must be a table, got 3"),
    ("reference start bad", setter("reference.start", [0.0]),
     "reference.start: must be [x, y, theta] (m, m, rad), got [0.0]"),
    ("segments missing", setter("reference.segments", _DELETE),
     "reference.segments: missing (an array of tables)"),
    ("segments empty", setter("reference.segments", []),
     "reference.segments: needs at least 1 [[reference.segments]] table, got 0"),
    ("segment unknown field", setter("reference.segments[0].speed", 1.0),

     "reference.segments[0].speed: unknown field (allowed: driven, omega, until, v)"),
    ("segment until negative", setter("reference.segments[0].until", -1.0),

     "reference.segments[0].until: must be > 0 and at most 1e+06 s, got -1"),
    ("segments out of order", setter("reference.segments[1].until", 5.0),

     "reference.segments[1].until: segments must be in time order (after 10.0), got 5.0"),
    ("segments end early", setter("reference.segments[1].until", 15.0),
     "reference.segments: the last segment ends at 15.0, before duration 20.0"),
    ("segment v missing", setter("reference.segments[0].v", _DELETE),

     "reference.segments[0].v: missing (a number)"),
    ("segment v non-finite", setter("reference.segments[0].v", math.nan),

     "reference.segments[0].v: must be a finite number in [-100, 100] m/s, got nan"),
    ("segment v absurd", setter("reference.segments[0].v", 1000.0),
     "reference.segments[0].v: must be in [-100, 100] m/s, got 1000"),
    ("segment omega absurd", setter("reference.segments[0].omega", -500.0),

     "reference.segments[0].omega: must be in [-100, 100] rad/s, got -500"),
    ("omega profile unknown field", setter("reference.segments[1].omega.sin", 1.0),

     "reference.segments[1].omega.sin: unknown field in a tanh profile (allowed: tanh, t0)"),
    ("omega profile t0 missing", setter("reference.segments[1].omega.t0", _DELETE),

     "reference.segments[1].omega.t0: missing (a tanh profile is { tanh, t0 })"),
    ("omega profile t0 negative", setter("reference.segments[1].omega.t0", -1.0),

     "reference.segments[1].omega.t0: must be in [0, 1e+06] s, got -1"),
    ("omega profile tanh non-finite", setter("reference.segments[1].omega.tanh", math.inf),

     "reference.segments[1].omega.tanh: must be a finite number in [-100, 100] rad/s, got inf"),
    # phases
    ("phases missing", setter("phases", _DELETE), "phases: missing (an array of tables)"),
    ("phases empty", setter("phases", []), "phases: needs at least 1 [[phases]] table, got 0"),
    ("phase unknown field", setter("phases[0].shape", "delta"),
     "phases[0].shape: unknown field (allowed: name, start, subgroups)"),
    ("first phase late", setter("phases[0].start", 1.0),
     "phases[0].start: the first phase must start at 0"),
    ("phase start negative", setter("phases[1].start", -1.0),
     "phases[1].start: must be in [0, 1e+06] s, got -1"),
    ("phases out of order", edit(lambda r: r["phases"].insert(
        2, {**copy.deepcopy(r["phases"][1]), "start": 4.0})),
     "phases[2].start: phases out of order: 4.0 after 8.0"),
    ("phase after the end", setter("phases[1].start", 20.0),
     "phases[1].start: starts at or after the end of the run (20.0)"),
    ("subgroups missing", setter("phases[0].subgroups", _DELETE),
     "phases[0].subgroups: missing (an array of tables)"),
    # subgroups
    ("subgroup unknown field", setter(f"{SG0}[0].shape", 1),
     "phases[0].subgroups[0].shape: unknown field (allowed: follows, leader, members, spacing)"),
    ("leader missing", setter(f"{SG0}[0].leader", _DELETE),
     "phases[0].subgroups[0].leader: missing (a robot id)"),
    ("leader unknown robot", setter(f"{SG0}[0].leader", "z"),
     "phases[0].subgroups[0].leader: unknown robot id 'z'"),
    ("leader not an id", setter(f"{SG0}[0].leader", [1]),
     "phases[0].subgroups[0].leader: must be a robot id, got [1]"),
    ("follows unknown robot", setter(f"{SG0}[1].follows", "z"),
     "phases[0].subgroups[1].follows: unknown robot id 'z'"),
    ("spacing negative", setter(f"{SG0}[1].spacing", -2.0),
     "phases[0].subgroups[1].spacing: must be in [0, 10000] m, got -2"),
    ("spacing zero when following", setter(f"{SG0}[1].spacing", 0.0),
     "phases[0].subgroups[1].spacing: a following subgroup needs a column spacing > 0"),
    ("member unknown field", setter(f"{SG0}[1].members[0].side", "left"),

     "phases[0].subgroups[1].members[0].side: unknown field (allowed: offset, robot)"),
    ("member unknown robot", setter(f"{SG0}[1].members[0].robot", "z"),

     "phases[0].subgroups[1].members[0].robot: unknown robot id 'z'"),
    ("member offset zero", setter(f"{SG0}[1].members[0].offset", 0.0),

     "phases[0].subgroups[1].members[0].offset: a member must sit beside its leader (offset "
     "!= 0)"),
    ("member offset missing", setter(f"{SG0}[1].members[0].offset", _DELETE),

     "phases[0].subgroups[1].members[0].offset: missing (a number)"),
    ("member offset non-finite", setter(f"{SG0}[1].members[0].offset", -math.inf),

     "phases[0].subgroups[1].members[0].offset: must be a finite number in [-10000, 10000] m, "
     "got -inf"),
    ("robot in two subgroups", setter(f"{SG0}[2].members", [{"robot": "c", "offset": 1.0}]),

     "phases[0].subgroups[2]: robot 'c' is in two subgroups"),
    ("leader twice", setter(f"{SG0}[2].leader", "b"),
     "phases[0].subgroups[2]: robot 'b' is in two subgroups"),
    ("robot in no subgroup", setter(f"{SG0}[1].members", []),
     "phases[0].subgroups: robot 'c' is in no subgroup"),
    ("two roots", setter(f"{SG0}[2].follows", _DELETE),
     "phases[0].subgroups: exactly one subgroup must track the reference (no 'follows'), "
     "found 2"),
    ("no root", edit(lambda r: r["phases"][0]["subgroups"][0].update(follows="d", spacing=2.0)),

     "phases[0].subgroups: exactly one subgroup must track the reference (no 'follows'), "
     "found 0"),
    ("dangling follows", setter(f"{SG0}[2].follows", "c"),
     "phases[0].subgroups: subgroup of 'd' follows 'c', which leads no subgroup (dangling "
     "reference)"),
    ("follows cycle", edit(lambda r: r["phases"][0]["subgroups"][1].update(follows="d")),

     "phases[0].subgroups: 'follows' forms a cycle through 'b'"),
    # noise, gains, limits, control
    ("noise unknown field", setter("noise.colour", 0.1),
     "noise.colour: unknown field (allowed: angular, heading, position, velocity)"),
    ("noise negative", setter("noise.position", -0.02),
     "noise.position: must be in [0, 10], got -0.02"),
    ("noise non-finite", setter("noise.velocity", math.inf),
     "noise.velocity: must be a finite number in [0, 10], got inf"),
    ("gains unknown field", setter("gains.k_x", 1.0),
     "gains.k_x: unknown field (allowed: eps, k_d, k_l, k_theta, omega_min, sigma)"),
    ("gain negative", setter("gains.k_l", -1.0),
     "gains.k_l: must be > 0 and at most 1e+06, got -1"),
    ("gain zero", setter("gains.sigma", 0.0), "gains.sigma: must be > 0 and at most 1e+06, got 0"),
    ("gain non-finite", setter("gains.k_theta", math.nan),
     "gains.k_theta: must be a finite number > 0 and at most 1e+06, got nan"),
    ("limits unknown field", setter("limits.a_max", 1.0),
     "limits.a_max: unknown field (allowed: omega_accel, omega_max, v_accel, v_max)"),
    ("limit negative", setter("limits.v_max", -1.0),
     "limits.v_max: must be > 0 and at most 100 m/s, got -1"),
    ("control unknown field", setter("control.filter", True),
     "control.filter: unknown field (allowed: column, compensate_lag, law, predict)"),
    ("compensate_lag on a unicycle", setter("control.compensate_lag", True),
     'control.compensate_lag: needs [plant] model = "diff-drive" (a unicycle has no motors '
     "to lag)"),
    ("plant key on a unicycle", setter("plant", {"motor_lag": 0.1}),
     'plant.motor_lag: belongs to model = "diff-drive", not "unicycle"'),
    ("plant model unknown", setter("plant", {"model": "tracked"}),
     "plant.model: must be \"diff-drive\" or \"unicycle\", got 'tracked'"),
    ("predict not a bool", setter("control.predict", "yes"),
     "control.predict: must be true or false, got 'yes'"),
    # faults
    ("faults unknown field", setter("faults.network", []),
     "faults.network: unknown field (allowed: links, process)"),
    ("link fault unknown field", setter("faults.links[0].loss", 0.1),
     "faults.links[0].loss: unknown field (allowed: burst_enter, burst_exit, burst_loss, "
     "down, drop, duplicate, end, jitter, latency, link, reorder, reorder_delay, start)"),
    ("link fault probability", setter("faults.links[0].drop", 1.5),
     "faults.links[0].drop: must be in [0, 1], got 1.5"),
    ("link fault negative latency", setter("faults.links[0].latency", -0.1),

     "faults.links[0].latency: must be in [0, 1e+06] s, got -0.1"),
    ("link fault ends before start", setter("faults.links[0].end", 0.5),

     "faults.links[0].end: must be after start (1.0), got 0.5"),
    ("link fault malformed", setter("faults.links[0].link", "a-b"),
     "faults.links[0].link: must be 'src->dst' (robot ids, ref or *), got 'a-b'"),
    ("link fault unknown robot", setter("faults.links[0].link", "a->z"),

     "faults.links[0].link: unknown robot id 'z'"),
    ("process fault unknown field", setter("faults.process[0].signal", 9),

     "faults.process[0].signal: unknown field (allowed: action, at, duration, target)"),
    ("process fault action", setter("faults.process[0].action", "explode"),

     'faults.process[0].action: must be one of "kill", "pause", "restart", got \'explode\''),
    ("process fault target", setter("faults.process[0].target", "z"),

     "faults.process[0].target: must be a robot id or 'world', got 'z'"),
    ("process fault at negative", setter("faults.process[0].at", -1.0),

     "faults.process[0].at: must be in [0, 1e+06] s, got -1"),
    ("process fault duration negative", setter("faults.process[0].duration", -1.0),

     "faults.process[0].duration: must be > 0 and at most 1e+06 s, got -1"),
    ("pause without duration", edit(lambda r: r["faults"]["process"][0].update(
        action="pause") or r["faults"]["process"][0].pop("duration")),

     "faults.process[0].duration: a pause needs a duration"),
    # Remark 2: a member as wide as the tightest turn radius would reverse
    ("remark 2 constant turn", setter(f"{SG0}[1].members[0].offset", -5.0),

     "phases[0].subgroups[1].members[0].offset: |-5.0| m is not below the reference's "
     "tightest turn radius 5 m in this phase (Remark 2: the inner robot would reverse)"),
    # ω = 0.6 tanh(t - 15) from 10 s: radius 0.5/0.6 < 1 m in the line phase, 1 m member
    ("remark 2 tanh turn", setter("reference.segments[1].omega.tanh", 0.6),

     "phases[1].subgroups[0].members[0].offset: |1.0| m is not below the reference's tightest "
     "turn radius 0.833 m in this phase (Remark 2: the inner robot would reverse)"),
]


def write(tmp_path: Path, raw: dict) -> Path:
    path = tmp_path / "broken.toml"
    path.write_text(to_toml(raw), encoding="utf-8")
    return path


def test_the_base_scenario_is_valid(tmp_path):
    scenario = load_scenario(write(tmp_path, base()))
    assert scenario.robot_ids == ("a", "b", "c", "d")
    assert scenario.change_times() == [8.0, 10.0, 15.0]


@pytest.mark.parametrize(("case", "make", "expected"), CASES, ids=[c[0] for c in CASES])
def test_rule(tmp_path, case, make, expected):
    path = write(tmp_path, make())
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert str(exc.value) == f"{path}: {expected}", case


def test_remark_2_radius_just_inside_is_accepted(tmp_path):
    # tightest radius in the delta phase: v/ω = 0.5/0.1 = 5 m
    raw = base()
    raw["phases"][0]["subgroups"][1]["members"][0]["offset"] = -4.99
    load_scenario(write(tmp_path, raw))


def test_broken_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\nduration = = 3\n', encoding="utf-8")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(f"{path}: not valid TOML")
    assert "line 2" in message


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError, match=r"nowhere\.toml: file not found$") as exc:
        load_scenario(path)
    assert str(exc.value) == f"{path}: file not found"


def test_unreadable_file(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert str(exc.value).startswith(f"{path}: cannot read") and "\n" not in str(exc.value)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)  # a directory


# ---------------------------------------------------------------- through the CLI

CLI_CASES = ["unknown top field", "robot id duplicate", "follows cycle", "remark 2 tanh turn",
             "segments end early"]


@pytest.mark.parametrize("case", CLI_CASES)
def test_cli_rejects_in_one_line(tmp_path, capsys, case):
    make, field = next((c[1], c[2].split(": ")[0]) for c in CASES if c[0] == case)
    path = write(tmp_path, make())
    assert main(["sim", str(path), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "\n" not in err and err.startswith("flexform sim: error: ")
    assert str(path) in err and field in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["broken", "missing", "invalid"])
def test_cli_subprocess_exit_2_without_traceback(tmp_path, kind):
    path = tmp_path / f"{kind}.toml"
    if kind == "broken":
        path.write_text("duration = [\n", encoding="utf-8")
    elif kind == "invalid":
        path.write_text(to_toml(setter("robots[2].id", "a")()), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "flexform", "sim", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and str(path) in lines[0]
    assert proc.stdout == ""


def test_start_plan_round_trips_and_tells_scenarios_apart():
    """The supervisor's start plan passes the codec; its digest is the same for a
    scenario and its TOML read back (what the launcher hands its children), and
    differs for any change."""
    import tomllib

    from flexform.bus.codec import PlanMsg, decode, encode
    from flexform.scenarios import (
        ScenarioMismatchError,
        check_start_plan,
        parse_scenario,
        scenario_digest,
        start_plan_args,
        to_toml,
        with_duration,
    )

    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        scenario = load_scenario(path)
        plan = decode(encode(PlanMsg(command="start", args=start_plan_args(scenario))), "plan")
        assert plan.args["robots"] == list(scenario.robot_ids)
        assert len(plan.args["link_faults"]) == len(scenario.link_faults)
        check_start_plan(plan.args, scenario)
        reread = parse_scenario(tomllib.loads(to_toml(scenario)), "reread")
        assert scenario_digest(reread) == scenario_digest(scenario)
        other = with_duration(scenario, scenario.duration + 1.0)
        with pytest.raises(ScenarioMismatchError, match="same file"):
            check_start_plan(plan.args, other)


def test_robot_id_limit_is_the_key_schema_limit():
    """A scenario robot id of MAX_ID_LEN characters is accepted and is a valid key id;
    one longer is refused by both (one definition of the limit, bus/keys.py)."""
    from flexform.bus.keys import Keys
    from flexform.ids import MAX_ID_LEN, is_robot_id
    from flexform.scenarios import parse_scenario

    def renamed(rid: str) -> dict:
        raw = copy.deepcopy(base())
        text = json.dumps(raw).replace('"d"', json.dumps(rid))
        return json.loads(text)

    longest = "r" * MAX_ID_LEN
    scenario = parse_scenario(renamed(longest), "limit.toml")
    assert longest in scenario.robot_ids and is_robot_id(longest)
    assert Keys("s").state(longest).endswith(f"/{longest}/state")
    with pytest.raises(ScenarioError, match=f"1-{MAX_ID_LEN} characters"):
        parse_scenario(renamed(longest + "r"), "limit.toml")
    assert not is_robot_id(longest + "r")


@pytest.mark.parametrize("reserved", ["ref", "world", "supervisor", "router", "agent"])
def test_reserved_ids_are_refused(reserved: str):
    from flexform.scenarios import parse_scenario

    raw = copy.deepcopy(base())
    raw["robots"][0]["id"] = reserved
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.id: .*not a reserved id"):
        parse_scenario(raw, "reserved.toml")

