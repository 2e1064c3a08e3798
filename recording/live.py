"""Recording a swarm run: a live Rerun recorder, and the files of a finished run.

Used by the supervisor command and by ``flexform up``; the supervisor process
itself only hands samples to whatever recorder it is given.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from flexform.analysis.result import EngineResult
from flexform.scenarios import Scenario


def live_recorder(scenario: Scenario, out_dir: Path | None, viewer: str,
                  live: bool = False) -> Any:
    """A live Rerun recorder for a viewer (it also writes out_dir/run.rrd), or None.
    ``live``: stream into the file during the run even without a viewer."""
    if viewer == "none" and not (live and out_dir is not None):
        return None
    from flexform.recording.rerun_log import Recorder
    rrd = None if out_dir is None else Path(out_dir) / "run.rrd"
    if rrd is not None:
        rrd.parent.mkdir(parents=True, exist_ok=True)
    recorder = Recorder(rrd_path=rrd, viewer=viewer, robot_ids=scenario.robot_ids)
    recorder.log_world(scenario)
    recorder.log_blueprint(safety=scenario.safety.on(scenario.world))
    if recorder.web_url:
        print(f"flexform: Rerun web viewer at {recorder.web_url}", file=sys.stderr, flush=True)
    return recorder


def hold_viewer(recorder: Any) -> None:
    """Keep a web viewer we serve up until the user is done, then stop it, so
    no process outlives the run (a native spawned viewer is the user's window)."""
    if recorder is None or not getattr(recorder, "web_url", None):
        return
    try:
        if sys.stdin.isatty():
            print(f"flexform: the run is over; the web viewer stays at {recorder.web_url} "
                  f"until you press Enter", file=sys.stderr, flush=True)
            sys.stdin.readline()
    except (KeyboardInterrupt, SystemExit):
        pass
    finally:
        recorder.stop_viewer()


def finish_recording(result: EngineResult, out_dir: Path | None, recorder: Any) -> None:
    """Outputs of a recorded run: the files of ``flexform sim`` and run.rrd."""
    if recorder is not None:
        recorder.close()
        hold_viewer(recorder)
    if out_dir is None:
        return
    from flexform.recording.files import write_run
    write_run(result, out_dir)
    write_replay(result, out_dir)
    if recorder is None:
        from flexform.recording.rerun_log import save_run
        save_run(result, out_dir)


#: the scenario a run with live changes really flew (flexform sim replays it)
REPLAY_FILE = "replay.toml"


def write_replay(result: EngineResult, out_dir: Path) -> Path | None:
    """If the run had live changes (drive keys, phase switches), write the
    scenario it flew, every change in it, to out_dir/replay.toml."""
    if not any(kind == "live" for _, kind, _ in result.events):
        return None
    from flexform.scenarios import to_toml
    path = Path(out_dir) / REPLAY_FILE
    path.write_text(to_toml(result.scenario), encoding="utf-8")
    return path
