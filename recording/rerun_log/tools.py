"""The rerun tools: viewer servers, merging .rrd parts, reading recordings back."""


from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from flexform.recording.rerun_log.tree import (
    DEFAULT_GRPC_PORT,
    SERVER_SETTLE,
    SERVER_START_TIMEOUT,
    RerunToolError,
)

if TYPE_CHECKING:

    pass

# ---------------------------------------------------------------- servers

def grpc_url(port: int = DEFAULT_GRPC_PORT, host: str = "127.0.0.1") -> str:
    return f"rerun+http://{host}:{port}/proxy"


def rerun_executable() -> Path:
    """The rerun binary of this environment.

    The bundled binary of the ``rerun_cli`` package (rerun-sdk's), not the
    ``bin/rerun`` wrapper script: the wrapper runs the binary as a child,
    so terminating the wrapper would leave a viewer or server behind.
    """
    import importlib.util

    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return Path(override)
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        bundled = Path(spec.origin).parent / "rerun"
        if bundled.is_file() and os.access(bundled, os.X_OK):
            return bundled
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return beside
    found = shutil.which("rerun")
    if found is None:
        raise RerunToolError("the rerun command-line tool is not installed "
                             "(pip install rerun-sdk, version 0.41)")
    return Path(found)


def tool_env() -> dict[str, str]:
    """Environment for the rerun tool: quiet (warnings would pop up as toasts in
    screenshots) and with a runtime dir (the viewer complains without one)."""
    env = dict(os.environ)
    env.setdefault("RUST_LOG", "error")
    if not env.get("XDG_RUNTIME_DIR") or not Path(env["XDG_RUNTIME_DIR"]).is_dir():
        run_dir = Path(os.environ.get("TMPDIR", "/tmp")) / f"flexform-xdg-{os.getuid()}"
        run_dir.mkdir(mode=0o700, exist_ok=True)
        env["XDG_RUNTIME_DIR"] = str(run_dir)
    return env


def listening(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def start_server(what: str, cmd: list[str], port: int, log: Path | None, *,
                  extra_port: int | None = None) -> subprocess.Popen:
    """Start a rerun viewer/server in its own session; wait until it listens."""
    out = open(log, "wb") if log is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out,
                                env=tool_env(), start_new_session=True)
    finally:
        if log is not None:
            out.close()
    deadline = time.monotonic() + SERVER_START_TIMEOUT
    ports = [port] + ([extra_port] if extra_port is not None else [])
    settled = None
    while True:
        if settled is None and all(listening(p) for p in ports):
            settled = time.monotonic() + SERVER_SETTLE
        if settled is not None and time.monotonic() >= settled:
            break
        if proc.poll() is not None:
            why = _last_line(log) if log is not None else ""
            raise RerunToolError(f"{what} exited with status {proc.returncode} as it started"
                                 + (f": {why}" if why else ""))
        if time.monotonic() > deadline:
            proc.terminate()
            raise RerunToolError(f"{what} did not listen on port {port} within "
                                 f"{SERVER_START_TIMEOUT:.0f} s")
        time.sleep(0.05)
    return proc


def _last_line(log: Path) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


# ---------------------------------------------------------------- files

def _run_tool(args: list[str], what: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(rerun_executable()), *args], capture_output=True, text=True,
                          env=tool_env(), check=False)
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or proc.stdout).splitlines() if ln.strip()]
        raise RerunToolError(f"{what} failed (status {proc.returncode}): "
                             f"{lines[-1] if lines else 'no output'}")
    return proc


def merge_rrd(parts: Iterable[str | Path], out: str | Path) -> Path:
    """Merge the per-process parts of a run into one .rrd with a footer.

    ``rerun rrd optimize`` merges and compacts: the many small chunks a
    Recorder sends (one per entity per flush) become a few large ones, a
    third of the size of ``rerun rrd merge``'s output. Parts that do not
    exist (a process that never started) are skipped; a part without a
    footer or cut short (a process that crashed) is read up to its last
    whole message (``--continue-on-error``).
    """
    present = [str(p) for p in parts if Path(p).is_file()]
    if not present:
        raise RerunToolError(f"merge into {out}: none of the parts exist")
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    _run_tool(["rrd", "optimize", "--continue-on-error", "-o", str(tmp), *present],
              f"rerun rrd optimize (merge) into {out}")
    tmp.replace(out)
    return out


def run_parts(run_dir: str | Path) -> list[Path]:
    """The per-process parts of a run: ``run.<process>.rrd``."""
    return sorted(Path(run_dir).glob("run.*.rrd"))


def verify_rrd(path: str | Path) -> None:
    """``rerun rrd verify``: raises RerunToolError unless the file loads, footer included."""
    _run_tool(["rrd", "verify", str(path)], f"rerun rrd verify {path}")


def recording_entities(path: str | Path) -> dict[str, int]:
    """Entity paths of the recording in an .rrd (no leading '/') and their row counts."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a part without footer is read by a full scan
        reader = RrdReader(str(path))
        rows: dict[str, int] = {}
        for chunk in reader.stream():
            name = chunk.entity_path.lstrip("/")
            rows[name] = rows.get(name, 0) + chunk.num_rows
    return rows


def recording_ids(path: str | Path) -> list[str]:
    """Recording ids of the recording stores in an .rrd (one, for a merged run)."""
    import warnings

    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [s.recording_id for s in RrdReader(str(path)).recordings()]
