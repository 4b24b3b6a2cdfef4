"""Hang guards that follow the machine's speed, measured when the guard is set.

A test that waits for a child process or a file needs a bound, or a hang would stop the
suite; a fixed bound instead fails the test on a loaded machine, where everything takes
several times longer. :func:`hang_guard` takes what the wait costs on a quiet machine
and scales it by how much slower this machine runs a fixed piece of work right now.
"""

from __future__ import annotations

import time

__all__ = ["QUIET_PROBE_S", "hang_guard", "slowdown"]

#: The probe's time on this project's 2-core machine when quiet (the best of three, s;
#: measured 0.0155-0.026 s on 2026-12-17: the fastest of those).
QUIET_PROBE_S = 0.0155
#: A guard is this many times the quiet cost: it only catches hangs, it measures nothing.
MARGIN = 20.0


def _probe() -> float:
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        x = 0
        for i in range(200_000):
            x += i * i % 7
        best = min(best, time.perf_counter() - t)
    return best


def slowdown() -> float:
    """How many times slower than quiet this machine runs Python now (at least 1)."""
    return max(1.0, _probe() / QUIET_PROBE_S)


def hang_guard(quiet_s: float) -> float:
    """A timeout (s) for a wait of ``quiet_s`` seconds on a quiet machine: ``MARGIN``
    times that, times the slowdown measured now."""
    return MARGIN * quiet_s * slowdown()
