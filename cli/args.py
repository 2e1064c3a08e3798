"""Argument types shared by the commands: one spelling of each check and its message.

argparse turns the ArgumentTypeError into ``flexform X: error: argument --flag: ...``
with exit status 2, before any work starts.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
from collections.abc import Callable
from pathlib import Path


def positive_float(text: str) -> float:
    """A finite number > 0 (durations)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def whole(low: int) -> Callable[[str], int]:
    """A whole number >= ``low`` (seeds, counts)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value
    return parse


def output_dir(text: str) -> Path:
    """A folder the run can write into: a path that cannot be written fails here, in
    one line, instead of after the whole simulation. Folders made to find out are
    removed again, so a run refused later (a bad scenario) leaves nothing behind."""
    path = Path(text)
    missing = [p for p in (path, *path.parents) if not p.exists()]
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(13, "permission denied")
    except OSError as err:
        raise argparse.ArgumentTypeError(
            f"cannot write into the output folder {text!r}: {err.strerror or err}") from None
    finally:
        for made in missing:  # deepest first
            with contextlib.suppress(OSError):
                made.rmdir()
    return path


def local_endpoint(text: str) -> str:
    """A zenoh TCP endpoint on this machine's loopback, ``tcp/127.x.x.x:PORT``
    (a local swarm never listens beyond 127.0.0.0/8)."""
    host, _, port = text.removeprefix("tcp/").rpartition(":")
    if not text.startswith("tcp/127.") or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(
            f"must be tcp/127.x.x.x:PORT (loopback only), got {text!r}")
    return f"tcp/{host}:{port}"
