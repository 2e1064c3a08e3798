"""The supervisor's journal: what it recorded, on disk before it is anywhere else.

A supervisor killed mid-run (SIGKILL: no ``finally``) would take its in-memory
recording with it. With a journal, every state and truth message it records
is appended as it came (key and payload, the msgpack bytes of the wire) to
``supervisor.journal`` in the run folder, one ``os.write`` per clock tick:
the kernel has the bytes once the call returns, so a SIGKILL loses at most
the samples of the tick in progress, which no file could have held yet. A
supervisor started again with the same journal replays it through its own
handlers first (the same decoding and checks), then appends: the run's files
at the end hold what every incarnation recorded.

Frame: ``<tag:1><key length:2><payload length:4><key><payload>``, little-endian;
a torn last frame (a crash inside ``write``) is ignored.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from flexform.bus.node import PUT, Inbound

JOURNAL_FILE = "supervisor.journal"
#: the inbox tags journaled, by their one-byte frame tag
TAGS = {"state": b"s", "truth": b"t"}
_HEADER = struct.Struct("<cHI")
_BY_BYTE = {v: k for k, v in TAGS.items()}


class Journal:
    """Append-only journal of recorded samples; :meth:`flush` once per tick."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.path.exists():  # a torn frame of a crashed life must not hide what follows
            os.truncate(self.path, whole_length(self.path))
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._buf = bytearray()
        self.frames = 0

    def add(self, item: Inbound) -> None:
        tag = TAGS.get(item.tag)
        if tag is None:
            return
        key = item.key.encode()
        self._buf += _HEADER.pack(tag, len(key), len(item.payload))
        self._buf += key
        self._buf += item.payload
        self.frames += 1

    def flush(self) -> None:
        if self._buf:
            os.write(self._fd, self._buf)
            self._buf.clear()

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1


def _spans(data: bytes) -> Iterator[tuple[bytes, int, int, int]]:
    """(tag, start of key, start of payload, end) of every whole frame."""
    at = 0
    while at + _HEADER.size <= len(data):
        tag, key_len, payload_len = _HEADER.unpack_from(data, at)
        start = at + _HEADER.size
        end = start + key_len + payload_len
        if end > len(data) or tag not in _BY_BYTE:
            return  # a torn tail
        yield tag, start, start + key_len, end
        at = end


def whole_length(path: Path) -> int:
    """The length of the journal's whole frames (what follows is torn)."""
    return max((end for *_, end in _spans(Path(path).read_bytes())), default=0)


def frames(path: Path) -> Iterator[Inbound]:
    """Every whole frame of a journal, as the inbox items they were."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return
    now = time.monotonic()
    for tag, key_at, payload_at, end in _spans(data):
        key = data[key_at:payload_at].decode(errors="replace")
        yield Inbound(_BY_BYTE[tag], key, data[payload_at:end], PUT, now)


def replay(path: Path, handle: Callable[[Inbound], None]) -> int:
    """Feed every frame of the journal at ``path`` to ``handle``; how many."""
    count = 0
    for item in frames(path):
        handle(item)
        count += 1
    return count
