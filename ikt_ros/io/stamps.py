"""How fast stamps advance against the samples a stream carries (issue 13, class 15).

:class:`StreamPace` measures the sample rate a stream's stamps imply: the samples of each message
over the stamp time to the next message, summed over *contiguous* stretches only. A pause in the
recording (the robot idle between trials, a dropped connection) is not time in which samples
were due, so an interval longer than :data:`PAUSE_FACTOR` times what its message's samples last
at the declared rate (and at least :data:`MIN_PAUSE_S`) is left out. Without that, a long gap
between trials made ``ikt extract`` and ``ikt inspect`` claim a wrong audio sample rate.
``ikt inspect`` and the extraction summary use this one measure.
"""

from __future__ import annotations

from dataclasses import dataclass

PAUSE_FACTOR = 20.0
"""An interval this many times longer than its message's duration is a pause, not audio."""
MIN_PAUSE_S = 0.5
"""Intervals shorter than this always count (stamp jitter on small chunks)."""
MIN_SPAN_NS = 1_000_000_000
"""Contiguous stamp time needed before a rate is reported."""


@dataclass
class StreamPace:
    """Running measure of samples per second of stamp time at a declared ``rate_hz``."""

    rate_hz: float
    samples: int = 0
    span_ns: int = 0
    pauses: int = 0
    _last_ns: int | None = None
    _last_samples: int = 0

    def add(self, t_ns: int, samples: int) -> None:
        """One message stamped ``t_ns`` carrying ``samples`` samples (frames)."""
        if self._last_ns is not None and t_ns >= self._last_ns:
            interval = t_ns - self._last_ns
            due_s = self._last_samples / self.rate_hz if self.rate_hz > 0 else 0.0
            if interval <= max(MIN_PAUSE_S, PAUSE_FACTOR * due_s) * 1e9:
                self.samples += self._last_samples
                self.span_ns += interval
            else:
                self.pauses += 1
        self._last_ns, self._last_samples = t_ns, samples

    def measured_hz(self) -> float | None:
        """Samples per second over the contiguous stretches, or None before :data:`MIN_SPAN_NS`."""
        if self.span_ns < MIN_SPAN_NS:
            return None
        return self.samples * 1e9 / self.span_ns

    def disagrees(self, tolerance: float) -> float | None:
        """The measured rate when it is more than ``tolerance`` off the declared one, else None."""
        measured = self.measured_hz()
        if measured is None or self.rate_hz <= 0 or abs(measured / self.rate_hz - 1) <= tolerance:
            return None
        return measured
