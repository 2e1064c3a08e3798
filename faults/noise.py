"""Measurement noise on what a robot hears from another robot.

Drawn from the counter-based random numbers (faults/rng.py), per link and
message, like the link model's decisions: the engine and an agent process
draw the same noise for the same message.
"""

from __future__ import annotations

from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from flexform.faults.links import FaultSpecError
from flexform.faults.rng import CH_NOISE, extend, extend_int, mix_keys, signed_unit, uniform_int
from flexform.schema import FieldError, Record, number

#: largest amplitude of any component (m, m/s, rad/s, rad)
MAX_NOISE = 10.0
Amplitude = number(0.0, MAX_NOISE)


class MeasurementNoise(Record, frozen=True, dict=True):  # dict: room for the cached draws
    """Zero-mean uniform noise on what a robot hears from another robot.

    Amplitudes: ``position`` [m] on x and y, ``velocity`` [m/s] on v,
    ``angular`` [rad/s] on ω, ``heading`` [rad] on θ. The paper uses 0.02 on
    positions and velocities. Not applied to the formation reference.
    """

    field_error: ClassVar[type[FieldError]] = FaultSpecError

    position: Amplitude = 0.0
    velocity: Amplitude = 0.0
    angular: Amplitude = 0.0
    heading: Amplitude = 0.0

    @property
    def amplitudes(self) -> tuple[float, float, float, float, float]:
        """Per component of a state (x, y, θ, v, ω)."""
        return (self.position, self.position, self.heading, self.velocity, self.angular)

    @cached_property
    def _noisy(self) -> tuple[tuple[int, ...], tuple[float, ...]]:  # (once, not per draw)
        noisy = [i for i, a in enumerate(self.amplitudes) if a > 0.0]  # components with noise
        return tuple(noisy), tuple(self.amplitudes[i] for i in noisy)

    def sample(self, seed, src_key, dst_key, seq) -> tuple[np.ndarray, ...]:
        """Noise for each of (x, y, θ, v, ω), broadcast over the inputs."""
        shape = np.broadcast_shapes(np.shape(seed), np.shape(src_key), np.shape(dst_key),
                                    np.shape(seq))
        out = [np.zeros(shape) for _ in range(5)]
        components, drawn = self.sample_link(mix_keys(seed, src_key, dst_key), seq)
        for i, d in zip(components, drawn, strict=True):
            out[i] = np.broadcast_to(d, shape).copy() if d.shape != shape else d
        return tuple(out)

    def sample_link(self, link, seq, scale=1.0) -> tuple[tuple[int, ...], Any]:
        """Noise of message ``seq`` on a link ``link = flexform.faults.rng.mix_keys(seed,
        src_key, dst_key)`` (mixed once per link): ``(components, noise)``, the
        indices into (x, y, θ, v, ω) with a non-zero amplitude and their noise
        stacked on a new first axis. Components without noise cost no draw (the
        draws are independent per component). ``scale`` (broadcasting against
        the links) multiplies the amplitudes. With Python ints for ``link`` and
        ``seq`` (an agent's one message): a tuple of Python floats, the same numbers."""
        components, amplitudes = self._noisy
        if type(link) is int and type(seq) is int:  # what extend() would take its int path for
            at_seq = extend_int(link, seq) if components else 0  # (no noise: no draw at all)
            return components, tuple([amp * scale * (2.0 * uniform_int(at_seq, CH_NOISE + i) - 1.0)
                                      for i, amp in zip(components, amplitudes, strict=True)])
        if not components:
            return (), np.zeros((0, *np.shape(seq)))
        at_seq = extend(link, seq)
        shape = (-1, *[1] * at_seq.ndim)
        channels = (CH_NOISE + np.array(components, dtype=np.uint64)).reshape(shape)
        amps = np.array(amplitudes).reshape(shape) * scale
        return components, signed_unit(extend(at_seq, channels), amps)
