"""The delivery rule of lockstep runs and the engine: which message a receiver uses.

A message sent at tick j with a delay of d ticks is due at tick j + d + 1 (the
information rule: at tick k a robot sees what was sent by k - 1), and a
receiver uses the newest message due; older ones arriving after it are
"late". The fate of each message (delivered, its delay) is the link model's
(faults/links.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexform.faults.links import NO_FAULT, Fate


def delay_ticks(delay: np.ndarray, dt: float) -> np.ndarray:
    """A delay in seconds as whole ticks (lockstep and engine)."""
    return np.rint(np.asarray(delay) / dt).astype(np.int64)


class Arrivals(NamedTuple):
    newest: np.ndarray  #: seq of the newest message due and newer than held, else -1
    arrived: np.ndarray  #: messages that became due at this tick
    late: np.ndarray  #: of those, how many were not used (a newer one was there)


class DeliveryBuffer:
    """The lockstep delivery rule, vectorized over a batch shape.

    Remembers the due tick of each of the last ``horizon`` messages of a
    link (one message per tick). :meth:`arrivals` at tick k answers which
    message a receiver should use: the newest one with due <= k. The engine
    holds one buffer for all (trials, robots); a lockstep agent holds one of
    shape () for its single upstream link and waits for exactly that message.
    """

    _NEVER = np.iinfo(np.int64).max

    def __init__(self, shape: tuple[int, ...], horizon: int) -> None:
        self.horizon = max(int(horizon), 2)
        # one link (an agent): plain Python numbers in and out, no 0-d arrays
        self._scalar = shape == ()
        self._seq = np.full((self.horizon, *shape), -1, dtype=np.int64)
        self._due = np.full((self.horizon, *shape), self._NEVER, dtype=np.int64)
        # How many consecutive messages up to ``_last`` went out on every link and
        # arrive at the next tick: from ``horizon`` on, the buffer holds exactly
        # those and arrivals() need not look at it (the usual run without faults).
        self._prompt, self._last = 0, -2

    def reset(self, mask: np.ndarray | bool = True) -> None:
        """Forget everything on the links where ``mask`` is true (link changed)."""
        if self._scalar:
            if bool(mask):
                self._seq[:], self._due[:], self._prompt = -1, self._NEVER, 0
            return
        mask = np.broadcast_to(np.asarray(mask, dtype=bool), self._seq.shape[1:])
        self._seq[:, mask] = -1
        self._due[:, mask] = self._NEVER
        if mask.any():
            self._prompt = 0

    def record(self, seq: int, fate: Fate, dt: float, sent: np.ndarray | bool = True) -> None:
        """Note that message ``seq`` was sent (where ``sent``) with this fate."""
        slot = seq % self.horizon
        if self._scalar:
            self._record_one(seq, slot, fate, dt, bool(sent))
            return
        sent = np.broadcast_to(np.asarray(sent, dtype=bool), self._seq.shape[1:])
        if np.ndim(fate.delivered) == 0 and np.ndim(fate.delay) == 0 and sent.all():
            # one fate for every link, all sent (a tick without faults): fill the slot
            ticks = 0 if fate is NO_FAULT else min(int(delay_ticks(fate.delay, dt)),
                                                   self.horizon - 2)
            self._seq[slot] = seq
            self._due[slot] = seq + ticks + 1 if fate.delivered else self._NEVER
            prompt = bool(fate.delivered) and ticks == 0
            self._prompt = self._prompt + 1 if prompt and seq == self._last + 1 else int(prompt)
            self._last = seq
            return
        self._prompt, self._last = 0, seq
        ticks = np.minimum(delay_ticks(fate.delay, dt), self.horizon - 2)
        due = np.where(fate.delivered & sent, seq + ticks + 1, self._NEVER)
        self._seq[slot] = np.where(sent, seq, -1)
        self._due[slot] = due

    def _record_one(self, seq: int, slot: int, fate: Fate, dt: float, sent: bool) -> None:
        """:meth:`record` for one link, on Python numbers."""
        delivered = sent and bool(fate.delivered)
        ticks = 0 if fate is NO_FAULT else min(int(delay_ticks(fate.delay, dt)),
                                               self.horizon - 2)
        self._seq[slot] = seq if sent else -1
        self._due[slot] = seq + ticks + 1 if delivered else self._NEVER
        prompt = delivered and ticks == 0
        self._prompt = self._prompt + 1 if prompt and seq == self._last + 1 else int(prompt)
        self._last = seq

    def arrivals(self, tick: int, held: np.ndarray) -> Arrivals:
        """Messages due at ``tick``; ``held`` is the seq each receiver holds (-1: none)."""
        if self._scalar:
            return self._arrivals_one(tick, int(held))
        if self._prompt >= self.horizon and tick == self._last + 1:
            # every slot holds one of the last messages, each due the tick after its
            # send: the one due now is the last, on every link
            newest = np.where(np.asarray(held) < self._last, self._last, -1)
            arrived = np.ones(self._seq.shape[1:], dtype=np.int64)
            return Arrivals(newest, arrived, (newest < 0).astype(np.int64))
        arrived = (self._due == tick).sum(axis=0)
        # The newest message due is usable if it is newer than the one held (then
        # it is the newest usable one; if not, no message due is newer).
        newest_due = np.where(self._due <= tick, self._seq, -1).max(axis=0)
        newest = np.where(newest_due > held, newest_due, -1)
        # Held is updated every tick, so a usable message is one due now: of the
        # messages due now, all but the one used are late.
        late = arrived - (newest >= 0)
        return Arrivals(newest, arrived, np.maximum(late, 0))

    def _arrivals_one(self, tick: int, held: int) -> Arrivals:
        """:meth:`arrivals` for one link, as Python ints (the same rule)."""
        if self._prompt >= self.horizon and tick == self._last + 1:
            newest = self._last if held < self._last else -1
            return Arrivals(newest, 1, int(newest < 0))
        arrived = int((self._due == tick).sum())
        newest_due = int(np.where(self._due <= tick, self._seq, -1).max())
        newest = newest_due if newest_due > held else -1
        return Arrivals(newest, arrived, max(arrived - (newest >= 0), 0))
