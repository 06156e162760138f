"""The board's clock on the host's: board ticks (ms, wrapping at 2^30) put on the clock of the robot's poses.

    est = ClockOffset()
    est.observe(host_s, tick)        # each time a frame arrives: the host's time then, the newest tick in it
    est.offset_s                     # host time minus board time, in s (the best estimate so far)
    est.host_time(tick)              # a tick on the host's clock, s

A tick is unwrapped against the last one seen (wirepos.ticks_diff, as the board's time.ticks_diff), so a
stream keeps counting across the wrap at 2^30 ms (12.4 days) as long as two ticks in a row are less than
2^29 ms apart. Every observation is taken at or after the moment its tick names (a frame is received after
its samples were taken), so host_s - board_s is the offset plus a delay that is never negative: the
estimate is the smallest such difference seen (the minimum filter of one-way clock synchronisation, as in
NTP's clock filter, RFC 5905 section 10), and spread_s the median delay above it. The two clocks are taken
to run at the same rate (a board's crystal is within 40 ppm: 24 ms in ten minutes).
"""

from __future__ import annotations

import math
import statistics

from magfuse.fw.wirepos import TICKS_PERIOD, ticks_diff


class TickUnwrapper:
    """Board ticks as one count of milliseconds that keeps going across the wrap; the first tick is 0."""

    def __init__(self):
        self.last_tick: int | None = None
        self.last_ms = 0

    def __call__(self, tick: int) -> int:
        tick = int(tick) % TICKS_PERIOD
        if self.last_tick is None:
            self.last_tick, self.last_ms = tick, 0
            return 0
        ms = self.last_ms + ticks_diff(tick, self.last_tick)
        self.last_tick, self.last_ms = tick, ms
        return ms


class ClockOffset:
    """Host time = board time + offset_s, from (host time, tick) observations (see the module docstring)."""

    def __init__(self):
        self.unwrap = TickUnwrapper()
        self.diffs: list[float] = []
        self.offset_s = math.nan

    def observe(self, host_s: float, tick: int) -> float:
        """One observation; returns the estimate after it."""
        d = float(host_s) - self.unwrap(tick) / 1000.0
        self.diffs.append(d)
        if not d >= self.offset_s:  # also the first (nan)
            self.offset_s = d
        return self.offset_s

    @property
    def spread_s(self) -> float:
        """The median delay of the observations above the estimate (nan before the first)."""
        return statistics.median(self.diffs) - self.offset_s if self.diffs else math.nan

    def board_s(self, tick: int) -> float:
        """A tick as board seconds on the unwrapped count (advances the unwrapping reference)."""
        return self.unwrap(tick) / 1000.0

    def host_time(self, tick: int) -> float:
        """A tick on the host's clock, s; nan before the first observation."""
        return self.board_s(tick) + self.offset_s
