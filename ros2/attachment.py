"""The attachment rmw_zenoh puts on every sample, and expects on every sample it takes.

A sample without one is dropped by the receiving rmw_zenoh node, and a malformed
one can abort it: so exactly these bytes, never anything else.

- ``"new"`` (Jazzy 0.2.4 and later, Kilted, Rolling 0.6+; rmw_zenoh #601/#605,
  ``attachment_helpers.cpp``): zenoh-ext serialization of (int64 sequence number,
  int64 source timestamp in ns since the epoch, std::array<uint8_t, 16> GID) =
  ``i64 LE | i64 LE | 0x10 | 16 bytes``, 33 bytes; the array is a sequence to
  zenoh-cpp, hence its LEB128 length byte.
- ``"keyed"`` (Jazzy 0.2.0-0.2.3): the same three values each after its name as a
  zenoh-ext string (LEB128 length + UTF-8): 77 bytes.

Humble's 24-byte GID is not supported (Humble's rmw_zenoh is another generation).
The sequence starts at 1 and rises by exactly 1 per publisher, or the receiver
reports lost messages.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

GID_SIZE = 16  #: RMW_GID_STORAGE_SIZE on Jazzy and later
LAYOUTS = ("new", "keyed")
_NAMES = (b"sequence_number", b"source_timestamp", b"source_gid")
_NEW = struct.Struct("<qqB")


class AttachmentError(ValueError):
    """Bytes that are not an rmw_zenoh attachment of the expected layout."""


class Attachment(NamedTuple):
    sequence_number: int
    source_timestamp: int  #: ns since the Unix epoch
    source_gid: bytes  #: 16 bytes


def _label(name: bytes) -> bytes:
    return bytes((len(name),)) + name  # each name is shorter than 128: one LEB128 byte


def encode_attachment(seq: int, timestamp_ns: int, gid: bytes, layout: str = "new") -> bytes:
    """The attachment of one sample in ``layout`` (see the module's docstring)."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, got {len(gid)}")
    if layout == "new":
        return _NEW.pack(seq, timestamp_ns, GID_SIZE) + gid
    if layout == "keyed":
        seq_name, stamp_name, gid_name = (_label(n) for n in _NAMES)
        return (seq_name + struct.pack("<q", seq) + stamp_name + struct.pack("<q", timestamp_ns)
                + gid_name + bytes((GID_SIZE,)) + gid)
    raise ValueError(f"attachment layout must be one of {LAYOUTS}, got {layout!r}")


def decode_attachment(raw: bytes | None, layout: str = "new") -> Attachment:
    """Parse an attachment as rmw_zenoh's receiver does (trailing bytes after the
    GID are ignored, as zenoh-cpp's deserializer ignores them); AttachmentError if
    it is missing, of another layout or too short."""
    if raw is None:
        raise AttachmentError("no attachment")
    if layout == "new":
        if len(raw) < _NEW.size + GID_SIZE or raw[16] != GID_SIZE:
            raise AttachmentError(f"not a 33-byte rmw_zenoh attachment ({len(raw)} bytes)")
        seq, stamp, _ = _NEW.unpack_from(raw)
        return Attachment(seq, stamp, bytes(raw[17:33]))
    expected = encode_attachment(0, 0, bytes(GID_SIZE), "keyed")
    if len(raw) < len(expected) or any(raw[i:i + len(p)] != p for i, p in _keyed_parts()):
        raise AttachmentError(f"not a keyed rmw_zenoh attachment ({len(raw)} bytes)")
    (seq,) = struct.unpack_from("<q", raw, 16)
    (stamp,) = struct.unpack_from("<q", raw, 41)
    return Attachment(seq, stamp, bytes(raw[61:77]))


def _keyed_parts() -> tuple[tuple[int, bytes], ...]:
    """(offset, bytes) of the fixed parts of a keyed attachment."""
    seq_name, stamp_name, gid_name = (_label(n) for n in _NAMES)
    return ((0, seq_name), (24, stamp_name), (49, gid_name + bytes((GID_SIZE,))))
