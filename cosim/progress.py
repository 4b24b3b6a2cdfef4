"""Progress of long commands on stderr: redrawn in place on a terminal, occasional plain
lines otherwise (a pipe, a CI log), nothing with ``--quiet``.

Our own rather than tqdm: tqdm redraws with carriage returns whatever the stream is, so a
CI log gets either hundreds of ``\\r`` fragments or nothing; here a stream that is not a
terminal gets a whole line at most every ``plain_every`` seconds, and the text carries
what a co-simulation user asks (simulated time, real-time factor, the command's ETA).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import TextIO

__all__ = ["Counter", "Progress", "Tracker", "format_seconds"]


def format_seconds(s: float) -> str:
    """``42 s``, ``3 min 05 s`` or ``2 h 03 min``."""
    s = max(0.0, s)
    if s < 60:
        return f"{s:.1f} s" if s < 10 else f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def _factor(r: float) -> str:
    """A real-time factor: ``35x``, ``2.5x``."""
    return f"{r:.0f}x" if r >= 10 else f"{r:.1f}x"


class Tracker:
    """The progress of one command made of several runs, planned up front.

    ``plan`` gives each run's steps and its kind (what sets its cost per step, e.g. the
    plant's tether model). :meth:`item` starts the next run and returns its
    :class:`Progress`. The command's ETA comes from measured runs only: each run's whole
    wall time (start-up, stepping and what its command does after it, until the next run
    starts) per step, by kind; a kind still running counts at its running rate; runs of a
    kind not measured yet are named, not guessed. With ``closing_lines`` each run ends
    with a line of its wall time and real-time factor; a caller that writes its own line
    per run (``compare``'s row) turns them off.
    """

    def __init__(self, plan: Sequence[tuple[int, str]], *, quiet: bool = False,
                 stream: TextIO | None = None, tty: bool | None = None,
                 plain_every: float = 10.0, closing_lines: bool = True,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.plan = [(max(1, steps), kind) for steps, kind in plan]
        self.items = len(self.plan)
        self.closing_lines = closing_lines
        self.quiet, self.stream = quiet, stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.plain_every, self.clock = plain_every, clock
        self.index = 0
        self.start = clock()
        self._started: float | None = None  # when the current run's item began
        self._spent: dict[str, list[float]] = {}  # kind -> [wall s, steps] of finished runs

    def say(self, text: str) -> None:
        """One whole line (unless quiet)."""
        if not self.quiet:
            self.stream.write(text + "\n")
            self.stream.flush()

    def item(self, label: str, steps: int, dt: float) -> Progress:
        """Start the next run of the plan, ``steps`` steps of ``dt`` seconds, named
        ``label``; the run before it is measured up to now."""
        now = self.clock()
        if self._started is not None and self.index <= self.items:
            last_steps, kind = self.plan[self.index - 1]
            spent = self._spent.setdefault(kind, [0.0, 0])
            spent[0] += now - self._started
            spent[1] += last_steps
        self._started = now
        self.index += 1
        return Progress(self, f"[{self.index}/{self.items}] {label}", steps, dt)

    def remaining(self, current_rate: float | None) -> tuple[float, list[str]]:
        """The runs after the current one: their time at the measured rates (s), and the
        kinds of those not measured, once per run. ``current_rate``: the current run's
        wall time per step so far (s), which stands for its kind until one has ended."""
        rates = {kind: wall / steps for kind, (wall, steps) in self._spent.items()}
        if current_rate is not None and 0 < self.index <= self.items:
            rates.setdefault(self.plan[self.index - 1][1], current_rate)
        seconds, unmeasured = 0.0, []
        for steps, kind in self.plan[self.index:]:
            if kind in rates:
                seconds += steps * rates[kind]
            else:
                unmeasured.append(kind)
        return seconds, unmeasured


class Progress:
    """Progress of one run; the master calls it with the steps done (0 when stepping
    starts, after the FMUs' start-up), then :meth:`finish`.

    Use :meth:`Tracker.item` to make one. The rate and the ETA count from the first
    call, so that start-up (extraction, instantiation, the tether table) does not skew
    them; the closing line gives both times.
    """

    def __init__(self, tracker: Tracker, label: str, steps: int, dt: float) -> None:
        self.tracker, self.label, self.steps, self.dt = tracker, label, max(1, steps), dt
        self.created = tracker.clock()
        self.start: float | None = None  # when stepping started
        self.last = self.created
        self.done = 0
        self._drawn = False

    def line(self, k: int, now: float) -> str:
        """The progress text after ``k`` steps at clock time ``now``."""
        tr = self.tracker
        elapsed = max(now - (self.start if self.start is not None else self.created), 1e-9)
        sim, total = k * self.dt, self.steps * self.dt
        digits = 0 if total >= 100 else 1
        text = (f"{self.label}: {100.0 * k / self.steps:3.0f} % ({sim:.{digits}f} of "
                f"{total:.{digits}f} s)")
        if k > 0:
            own = elapsed * (self.steps - k) / k
            text += f", {_factor(sim / elapsed)} real time, ETA {format_seconds(own)}"
            if tr.index < tr.items:
                # Its start-up counts: the runs after it have one too.
                later, unmeasured = tr.remaining((now - self.created) / k)
                text += f" (all: {format_seconds(own + later)}"
                if unmeasured:
                    kinds = " / ".join(dict.fromkeys(unmeasured))
                    text += f" + {len(unmeasured)} {kinds} run{'s' * (len(unmeasured) > 1)}"
                    text += " not yet timed"
                text += ")"
        return text

    def __call__(self, k: int) -> None:
        tr = self.tracker
        self.done = k
        now = tr.clock()
        if self.start is None:
            self.start = now
        if tr.quiet:
            return
        if tr.tty:
            if now - self.last >= 0.2 or not self._drawn:
                self.last, self._drawn = now, True
                tr.stream.write("\r\x1b[K" + self.line(k, now))
                tr.stream.flush()
        elif now - self.last >= tr.plain_every:
            self.last = now
            tr.say(self.line(k, now))

    def finish(self, steps_done: int | None = None) -> None:
        """End the run: one closing line with its wall time and real-time factor."""
        tr = self.tracker
        k = self.done if steps_done is None else steps_done
        if tr.quiet:
            return
        now = tr.clock()
        stepping = now - (self.start if self.start is not None else now)
        if tr.tty and self._drawn:
            tr.stream.write("\r\x1b[K")
            tr.stream.flush()
        if tr.closing_lines:
                tr.say(f"{self.label}: {k * self.dt:.4g} s simulated in {format_seconds(stepping)} "
                   f"({_factor(k * self.dt / max(stepping, 1e-9))} real time; "
                   f"{format_seconds(now - self.created)} with start-up)")


class Counter:
    """Progress of a command made of many whole runs (a campaign): runs done of
    ``total``, failures, rate and ETA; in place on a terminal, a line at most every
    ``plain_every`` seconds otherwise, nothing when quiet."""

    def __init__(self, label: str, total: int, *, quiet: bool = False,
                 stream: TextIO | None = None, tty: bool | None = None,
                 plain_every: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.label, self.total = label, total
        self.quiet, self.stream = quiet, stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.plain_every, self.clock = plain_every, clock
        self.last = clock()
        self.first: float | None = None  # when the first run finished: the rate counts from it
        self.done = self.failed = 0

    def begin(self, total: int) -> None:
        """Start counting ``total`` runs from now."""
        self.total, self.done, self.failed = total, 0, 0
        self.last = self.clock()
        self.first = None

    def say(self, text: str) -> None:
        """One whole line (unless quiet)."""
        if not self.quiet:
            self.stream.write(text + "\n")
            self.stream.flush()

    def line(self, now: float) -> str:
        """The progress text at clock time ``now``."""
        text = f"{self.label}: {self.done}/{self.total} runs"
        if self.failed:
            text += f" ({self.failed} failed)"
        # The rate of the runs themselves: from the first run's end, so that the workers'
        # start-up before it does not count as a slow run.
        if self.done >= 2 and self.first is not None and now > self.first:
            rate = (self.done - 1) / (now - self.first)
            text += (f", {rate * 60:.3g} runs/min, ETA "
                     f"{format_seconds((self.total - self.done) / rate)}")
        return text

    def __call__(self, failed: bool = False) -> None:
        """One more run finished."""
        self.done += 1
        self.failed += failed
        now = self.clock()
        if self.first is None:
            self.first = now
        if self.quiet:
            return
        if self.tty:
            self.stream.write("\r\x1b[K" + self.line(now))
            self.stream.flush()
        elif now - self.last >= self.plain_every or self.done == self.total:
            self.last = now
            self.say(self.line(now))

    def finish(self) -> None:
        """End the line on a terminal (where at least one run was drawn)."""
        if not self.quiet and self.tty and self.done:
            self.stream.write("\r\x1b[K")
            self.say(self.line(self.clock()))
