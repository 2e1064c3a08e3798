"""The supervisor's journal: what it recorded, on disk before it is anywhere else.

A supervisor killed mid-run (SIGKILL: no ``finally``) would take its in-memory
recording with it. With a journal (the folder ``journal/`` of the run), every
state and truth message it records is appended as it came (key and payload,
the msgpack bytes of the wire) to a frames file, one ``os.write`` per clock
tick: the kernel has the bytes once the call returns, so a SIGKILL loses at
most the samples of the tick in progress, which no file could have held yet.

Frames of a long run would take long to replay, so every :data:`SEGMENT`
ticks the rows recorded up to :data:`LAG` ticks ago are written as a segment
(``segment-<first>-<end>.npz``, through a temporary file and a rename: whole
or absent) and a new frames file begins; a frames file goes once the segment
after it covers every tick it can hold. A supervisor started again on the
same folder loads the segments, replays the frames left through its own
handlers (the same decoding and checks; a sample applied twice gives the same
arrays), then journals on: the run's files at the end hold what every life
of the supervisor recorded.

Frame: ``<tag:1><key length:2><payload length:4><key><payload>``, little-endian;
a torn last frame (a crash inside ``write``) is cut off before appending.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from flexform.bus.node import PUT, Inbound
from flexform.errors import UsageError

JOURNAL_DIR = "journal"
#: ticks per segment (30 s at dt = 0.01 s)
SEGMENT = 3000
#: how far behind the clock a segment ends [ticks]: later samples are rare
LAG = 200
#: the inbox tags journaled, by their one-byte frame tag
TAGS = {"state": b"s", "truth": b"t"}
_HEADER = struct.Struct("<cHI")
_BY_BYTE = {v: k for k, v in TAGS.items()}


class Journal:
    """Append-only journal of recorded samples, compacted into segments."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._buf = bytearray()
        self.frames = 0
        ends = [span[1] for span in segment_spans(self.folder)]
        self.covered = max(ends, default=0)  #: ticks [0, covered) are in segments
        numbers = [int(p.stem.split("-")[1]) for p in self.folder.glob("frames-*.bin")]
        self._number = max(numbers, default=0)
        self._fd = -1
        self._open(self._number or 1)

    def _open(self, number: int) -> None:
        path = self.folder / f"frames-{number:06d}.bin"
        if path.exists():  # a torn frame of a crashed life must not hide what follows
            os.truncate(path, whole_length(path))
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self._number = number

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

    def tick(self, clock: int, data: dict[str, np.ndarray]) -> None:
        """Once per clock tick: the frames to disk; a segment when one is due."""
        self.flush()
        end = min(clock - LAG, data["x"].shape[1])
        if end - self.covered >= SEGMENT:
            self.segment(data, self.covered, end)

    def segment(self, data: dict[str, np.ndarray], first: int, end: int) -> None:
        path = self.folder / f"segment-{first:09d}-{end:09d}.npz"
        part = path.with_suffix(".part")
        with part.open("wb") as f:
            np.savez(f, **{name: values[0, first:end] for name, values in data.items()})
        os.replace(part, path)
        self.covered = end
        os.close(self._fd)
        self._open(self._number + 1)
        # the frames file before the one just closed held ticks the segment now covers
        stale = self.folder / f"frames-{self._number - 2:06d}.bin"
        stale.unlink(missing_ok=True)

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1


def segment_spans(folder: Path) -> list[tuple[int, int, Path]]:
    out = []
    for path in sorted(Path(folder).glob("segment-*.npz")):
        _, first, end = path.stem.split("-")
        out.append((int(first), int(end), path))
    return out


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
    """The length of a frames file's whole frames (what follows is torn)."""
    return max((end for *_, end in _spans(Path(path).read_bytes())), default=0)


def frames(folder: Path) -> Iterator[Inbound]:
    """Every whole frame left in the journal, oldest file first, as inbox items."""
    now = time.monotonic()
    for path in sorted(Path(folder).glob("frames-*.bin")):
        data = path.read_bytes()
        for tag, key_at, payload_at, end in _spans(data):
            key = data[key_at:payload_at].decode(errors="replace")
            yield Inbound(_BY_BYTE[tag], key, data[payload_at:end], PUT, now)


def restore(folder: Path, data: dict[str, np.ndarray],
            handle: Callable[[Inbound], None]) -> tuple[int, int]:
    """Load the journal at ``folder`` into ``data`` (the recorder's (1, K, N)
    arrays): the segments, then every frame left through ``handle``.
    Returns (ticks from segments, frames replayed)."""
    ticks = 0
    for first, end, path in segment_spans(folder):
        _check_fits(folder, end, data)
        with np.load(path) as seg:
            for name, values in data.items():
                if name in seg:
                    values[0, first:end] = seg[name]
        ticks = max(ticks, end)
    count = 0
    for item in frames(folder):
        handle(item)
        count += 1
    return ticks, count


def _check_fits(folder: Path, end: int, data: dict[str, np.ndarray]) -> None:
    """A segment past the recording's last tick is another, longer run's journal."""
    samples = next(iter(data.values())).shape[1] if data else 0
    if end > samples:
        raise UsageError(f"the journal {folder} holds ticks up to {end}, past this "
                         f"scenario's {samples}: resume with the scenario that run "
                         f"flew (a soak's is {folder.parent / 'scenario.toml'})")
