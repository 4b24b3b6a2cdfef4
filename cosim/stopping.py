"""Ending a run on a signal: SIGINT, SIGTERM and SIGHUP stop it between two steps.

Inside :func:`deferred` (the master's stepping loop, writing a run's files) a stop signal
only sets a flag that the loop reads once a step: an exception raised at an arbitrary
point could land inside an FMU's Python code (pythonfmu then destroys the instance) or
in the middle of a CSV write. A second signal, or one outside (an FMU's initialization,
a figure, a model description being read) once :func:`install` is called (the CLI),
raises :class:`Interrupted`, so the ``finally`` clauses still remove temporary files.
:class:`Interrupted` is a :class:`BaseException`: no ``except Exception`` swallows or
relabels it; the CLI handles it once, at the top.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["STOP_SIGNALS", "Interrupted", "deferred", "die_with_parent", "install",
           "interruption_of", "live", "received", "reset", "signal_name"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies, however the parent
    ends (PR_SET_PDEATHSIG; a no-op where prctl is missing): for helper processes
    (the CSV writer, a local campaign's workers) that must not outlive their command."""
    import ctypes

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


class Interrupted(BaseException):
    """A stop signal arrived; ``exit_code`` is the shell's 128 + signal number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal_name(signum)}")


class _State:
    received: int | None = None
    depth = 0
    live = 0  # inside live(): the first signal raises, deferred or not
    flag = None  # ctypes.c_int, made on first use: the C loop's view of `received`


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15, and so on."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _handler(signum: int, _frame) -> None:
    first = _State.received is None
    _State.received = signum
    if _State.flag is not None:
        _State.flag.value = signum
    if _State.depth and first and not _State.live:
        return
    raise Interrupted(signum)


def received() -> int | None:
    """The stop signal received since the last :func:`reset`, if any."""
    return _State.received


def reset() -> None:
    """Forget a stop signal received before (a new run starts)."""
    _State.received = None
    if _State.flag is not None:
        _State.flag.value = 0


def flag():
    """A ``ctypes.c_int`` that holds the stop signal's number once one is received during
    the current run (0 before): compiled loops read it at every step."""
    import ctypes

    if _State.flag is None:
        _State.flag = ctypes.c_int(_State.received or 0)
    return _State.flag


@contextmanager
def live() -> Iterator[None]:
    """Within, even inside :func:`deferred`: a stop signal raises :class:`Interrupted` at
    once (work that must end promptly and leaves nothing half-written: an FMU's
    initialization)."""
    _State.live += 1
    try:
        if _State.received is not None and _State.depth:
            raise Interrupted(_State.received)
        yield
    finally:
        _State.live -= 1


@contextmanager
def interruption_of(*errors: type[BaseException]) -> Iterator[None]:
    """Within: an error of the kinds ``errors`` after a stop signal came is raised as the
    :class:`Interrupted` it is. A signal that lands in an FMU's Python code reaches the
    host as a failed FMI call (pythonfmu makes the exception a status), and from there as
    whatever error that failure makes."""
    try:
        yield
    except errors:
        if _State.received is not None:
            raise Interrupted(_State.received) from None
        raise


def install() -> None:
    """Make the stop signals raise :class:`Interrupted` (outside :func:`deferred`)."""
    for s in STOP_SIGNALS:
        signal.signal(s, _handler)


@contextmanager
def deferred() -> Iterator[None]:
    """Within: the first stop signal sets the flag :func:`received` reads (main thread
    only; elsewhere signals cannot be caught and nothing changes). A signal received
    before is kept: :func:`reset` forgets it."""
    main = threading.current_thread() is threading.main_thread()
    previous = {}
    _State.depth += 1
    if main:
        for s in STOP_SIGNALS:
            previous[s] = signal.signal(s, _handler)
    try:
        yield
    finally:
        _State.depth -= 1
        for s, h in previous.items():
            signal.signal(s, h)
