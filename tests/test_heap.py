"""flexform/heap.py: a long-running process gives freed memory back to the system."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flexform import heap
from flexform.cli import main as cli_main

pytestmark = pytest.mark.skipif(heap._glibc() is None, reason="glibc's malloc only")

#: freed and scattered: 60 MB of 700-byte blocks (malloc's, not Python's small-object
#: arenas), every 50th kept, so the heap's top cannot shrink by itself
FRAGMENT = """
import time
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20
junk = [bytearray(700) for _ in range(90000)]
keep = junk[::50]
del junk
print(round(rss(), 1), flush=True)
"""


def _run(code: str) -> list[float]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    return [float(v) for v in out.split()]


def test_trim_hands_scattered_free_memory_back() -> None:
    before, after = _run(FRAGMENT + """
from flexform import heap
assert heap.trim()
print(round(rss(), 1))
""")
    assert before - after > 20.0, (before, after)


def test_the_trimming_thread_does_it_without_being_asked() -> None:
    """Started once (a second call starts nothing), it trims on its own; a process
    without it keeps the memory."""
    held, trimmed = _run("""
from flexform import heap
assert heap.keep_resident_memory_flat(every=0.2) and heap.keep_resident_memory_flat()
import threading
assert [t.name for t in threading.enumerate()].count("heap-trim") == 1
""" + FRAGMENT + """
time.sleep(1.0)
print(round(rss(), 1))
""")
    assert held - trimmed > 20.0, (held, trimmed)
    # without it (FLEXFORM_HEAP_TRIM=0 turns it off), the memory stays held
    kept, still = _run("""
import os
os.environ["FLEXFORM_HEAP_TRIM"] = "0"
from flexform import heap
assert not heap.keep_resident_memory_flat(every=0.2)
""" + FRAGMENT + "time.sleep(1.0)\nprint(round(rss(), 1))\n")
    assert kept - still < 5.0, (kept, still)


@pytest.mark.parametrize("command", sorted(cli_main.LONG_RUNNING))
def test_every_long_running_command_keeps_its_memory_flat(command: str, monkeypatch) -> None:
    calls: list[str] = []
    monkeypatch.setattr(heap, "keep_resident_memory_flat", lambda: calls.append(command))
    parser = cli_main.build_parser(command)
    monkeypatch.setattr(cli_main, "build_parser", lambda _command: parser)
    monkeypatch.setattr(parser, "parse_args",
                        lambda argv: type("A", (), {"command": command, "func": lambda a: 0}))
    assert cli_main.main([command]) == 0
    assert calls == [command]

