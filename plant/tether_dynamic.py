"""Dynamic tether: a lumped-mass line on MoorDyn v2 (the ``moordyn`` package), ROV end driven.

The line runs from the stern to the ROV like the quasi-static one (:mod:`plant.tether`),
but its nodes have mass, added mass, axial stiffness ``EA`` and internal damping, so the
force on the ROV depends on the ROV's motion and on the line's history. MoorDyn works in
still water here: both ends move forward through it at the flow speed ``U`` (m/s; the
system's frame moves with the vessel), which makes a change of the current a change of
the ends' speed. The ROV end sits at the depth of the ROV; horizontally it is held at
``x_c`` (the held configuration) or, towed, it moves: its mass against its own drag in the
flow and the line's pull (a towed body's position is set by that balance: prescribing
it would pin a nearly taut line to within centimetres of its stretched length).

The coupling is explicit: :meth:`DynamicTether.advance` moves the ends over a step from
the ROV's state at its start (MoorDyn extrapolates them with their speed) and returns the
force at its end; the plant applies the mean of the forces at the step's two ends.

Initial state: MoorDyn's own initial-condition solver ignores a moving frame (and fails on a
nearly neutral line: NaN nodes), so it is skipped (``Init_NoIC``) and the line
is settled at start-up by running it with the ROV held at its initial depth until the
force on the ROV changes by less than :data:`SETTLE_TOL` of itself per second (a 50 m line
in 2.5 m/s of flow relaxes with a time constant of about 7 s: 40-80 s of line time,
1-6 s of wall time). The settled state is kept on disk (:mod:`plant.tether_cache`'s
folder, ``moordyn/``), keyed by everything that sets it, so a second run starts at once.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from paramspec import ParameterError, RovError
from plant.tether_cache import (
    cache_root,
    read_entry,
    read_regular,
    write_atomically,
    write_entry,
)

__all__ = [
    "DynamicTether",
    "DynamicTetherConfig",
    "DynamicTetherError",
    "TetherUnstableError",
    "moordyn_problem",
    "settled_cache",
]

#: Largest stable internal step over a segment's axial wave time ``l / c``, measured with
#: MoorDyn's RK2 on this line (25, 50 and 100 segments: stable at 0.53-0.62, unstable from
#: 0.62-0.88); the parameter's valid range stops at :data:`CFL_MAX`, below all of them.
CFL_MAX = 0.5
#: Fewest segments: the held (slack) line at rest at 10 m gives 41.7 N at 25 segments
#: against the quasi-static 41.5 N, but 55.2 N at 20 and 122.8 N at 10 (measured).
SEGMENTS_MIN = 25
SEGMENTS_MAX = 400
SETTLE_TOL = 1e-4  # 1, change of the ROV's force per second of line time at rest
SETTLE_MAX = 300.0  # s of line time the settling may take
SETTLE_STEP = 0.01  # s, communication step while settling
#: MoorDyn's initial line shape fails (NaN) on a nearly taut, nearly weightless line, as
#: the towed one is (chord 49.98 m of 50 m): the ROV end starts nearer the stern, at a
#: chord of at most this share of the length, and moves out over :data:`SETTLE_RAMP` s.
SLACK_START = 0.92
SETTLE_RAMP = 10.0
#: Most segment-steps the settling may cost at its longest (segments x SETTLE_MAX /
#: tether_dt): about 26 min at the 390 ns a segment-step measured here. A settling
#: usually ends after 25 s of line time, a twelfth of that. The defaults need 6e7.
SETTLE_WORK_MAX = 4e9
#: Force (N) beyond which the line is taken as numerically unstable (a real line breaks
#: long before: the plant's F_break, 20 kN by default, is checked first).
FORCE_LIMIT = 1e7


class DynamicTetherError(RovError, RuntimeError):
    """The dynamic tether cannot be set up or run (no working moordyn, MoorDyn refused)."""


class TetherUnstableError(DynamicTetherError):
    """MoorDyn's integration failed or its forces blew up: the line went unstable."""


@dataclass(frozen=True)
class DynamicTetherConfig:
    """The line and its numerics (SI units)."""

    L_c: float  # m, released length
    D_c: float  # m, diameter
    C_n: float  # 1, normal drag coefficient
    C_t: float  # 1, tangential drag coefficient (MoorDyn's CdAx, on pi D per metre)
    w_c: float  # N/m, wet weight per metre
    rho: float  # kg/m^3
    EA: float  # N, axial stiffness
    segments: int  # 1
    dt: float  # s, MoorDyn's internal step
    g: float = 9.81  # m/s^2

    @property
    def mass_per_length(self) -> float:
        """Mass per metre in air (kg/m): the displaced water plus the wet weight."""
        return self.rho * math.pi * self.D_c**2 / 4.0 + self.w_c / self.g

    def step_max(self) -> float:
        """Largest internal step (s) the line is stable with: :data:`CFL_MAX` times the
        time ``l / c`` an axial wave takes along one segment, ``c = sqrt(EA / m)``."""
        return CFL_MAX * (self.L_c / self.segments) / math.sqrt(self.EA / self.mass_per_length)


def moordyn_problem(full: bool = True) -> str | None:
    """Why ``moordyn`` cannot be used in this Python (one sentence), or None if it can.

    ``full=False`` imports only its compiled part (4 ms, what a broken install breaks) and
    looks the Python wrapper up (13 ms to import: an FMU checks this way at instantiation).
    """
    try:
        import cmoordyn  # noqa: F401

        if full:
            import moordyn  # noqa: F401
        elif importlib.util.find_spec("moordyn") is None:
            raise ModuleNotFoundError("No module named 'moordyn'")
    except Exception as exc:
        return (f"the dynamic tether (tether_model = 1) needs the moordyn package (MoorDyn "
                f"v2, pip install moordyn), which this Python cannot import: "
                f"{type(exc).__name__}: {exc}")
    return None


def check(cfg: DynamicTetherConfig, distance: float = 0.0) -> None:
    """Raise :class:`ParameterError` for a setting MoorDyn cannot run stably; ``distance``
    (m) is the straight distance from the stern to the ROV at the start."""
    if not SEGMENTS_MIN <= cfg.segments <= SEGMENTS_MAX:
        raise ParameterError("tether_segments", cfg.segments,
                             f"[{SEGMENTS_MIN}, {SEGMENTS_MAX}] (with fewer a slack line's force "
                             "is off by a third and more)")
    limit = cfg.step_max()
    if not 0.0 < cfg.dt <= limit:
        raise ParameterError(
            "tether_dt", cfg.dt,
            f"(0, {limit:.4g}]: at most {CFL_MAX:g} of the time an axial wave takes along "
            f"one segment (L_c / tether_segments = {cfg.L_c / cfg.segments:.4g} m at "
            f"sqrt(tether_EA / mass per metre) = "
            f"{math.sqrt(cfg.EA / cfg.mass_per_length):.4g} m/s)", "s")
    work = cfg.segments * SETTLE_MAX / cfg.dt
    if work > SETTLE_WORK_MAX:
        least = cfg.segments * SETTLE_MAX / SETTLE_WORK_MAX
        raise ParameterError(
            "tether_dt", cfg.dt,
            f"[{least:.4g}, {limit:.4g}] with {cfg.segments} segments: the line's settling "
            f"may take {SETTLE_MAX:g} s of line time, {work:.3g} segment-steps at this step, "
            f"at most {SETTLE_WORK_MAX:.3g} (minutes)", "s")
    if not distance < cfg.L_c:
        raise ParameterError("L_c", cfg.L_c,
                             f"({distance:.4g}, inf): longer than the distance from the stern "
                             "to the ROV at the start", "m")


def _input_file(cfg: DynamicTetherConfig, x0: float, z0: float) -> str:
    # MoorDyn v2 input; the line's type columns: Diam, Mass/m, EA, BA (negative: a
    # damping ratio), EI, Cd, Ca, CdAx, CaAx.
    return f"""--------------------- MoorDyn Input File ------------------------------------
rov-lfm-cosim tether
----------------------- LINE TYPES ------------------------------------------
TypeName   Diam    Mass/m     EA     BA/-zeta    EI    Cd     Ca    CdAx    CaAx
(name)     (m)     (kg/m)     (N)    (N-s/-)    (N-m^2) (-)   (-)   (-)     (-)
tether  {cfg.D_c!r} {cfg.mass_per_length!r} {cfg.EA!r} -0.8 0 {cfg.C_n!r} 1.0 {cfg.C_t!r} 0.0
---------------------- POINTS --------------------------------
ID   Attachment  X   Y   Z   Mass  Volume  CdA   CA
(#)   (-)        (m) (m) (m) (kg)  (m^3)  (m^2) (-)
1    Coupled     0   0   0   0     0      0     0
2    Coupled     {x0!r}  0   {z0!r} 0     0      0     0
---------------------- LINES --------------------------------------
ID   LineType  AttachA  AttachB  UnstrLen  NumSegs  Outputs
(#)  (name)    (#)      (#)      (m)       (-)      (-)
1    tether    1        2        {cfg.L_c!r}  {cfg.segments}  -
---------------------- OPTIONS -----------------------------------------
0        writeLog
{cfg.dt!r}     dtM
{cfg.rho!r}     rho
{cfg.g!r}     g
{10.0 * cfg.L_c!r}     WtrDpth
1        disableOutput
1        disableOutTime
------------------------- need this line -------------------------------------
"""


@contextlib.contextmanager
def _quiet_stdout():
    """MoorDyn's constructor prints a banner to the process's stdout (its log level is
    set only after): send file descriptor 1 to /dev/null meanwhile."""
    try:
        saved = os.dup(1)
    except OSError:  # no stdout at all: nothing to hide
        yield
        return
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.close(null)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def settled_cache() -> Path | None:
    """The folder of settled lines in the tether cache (None when the cache is off)."""
    root = cache_root()
    return root / "moordyn" if root is not None else None


class DynamicTether:
    """One MoorDyn line from the stern to the ROV, settled at the ROV's initial depth.

    Parameters
    ----------
    cfg : DynamicTetherConfig
        The line and its numerics (checked by :func:`check` first).
    x0 : float
        Horizontal distance stern -> ROV at the start (m): ``x_c``, or the quasi-static
        towed balance's.
    depth0 : float
        Initial depth of the ROV (m, positive down).
    U0 : float
        Flow speed past the system at the start (m/s).
    cache : pathlib.Path or None
        Folder for settled states (None: settle every time).
    towed : (float, float) or None
        ``(c_x, m_x)``: the ROV's horizontal drag ``c_x |w| w`` (N s^2/m^2, ``w`` the
        water's speed past it) and mass (kg) when it is towed; None when it is held.

    Attributes
    ----------
    F_c : float
        Vertical force on the ROV (N, positive up) at :attr:`t`.
    F_x : float
        Horizontal force on the ROV (N, positive aft).
    T_max : float
        The largest segment tension along the line (N): MoorDyn's, at :attr:`t`.
    t : float
        Time of the run (s) the line has reached.
    x_rov, u_rov : float
        The ROV's horizontal distance behind the stern (m) and speed aft (m/s).
    x0 : float
        The horizontal distance it was settled at (m).
    settle_time : float
        Line time (s) the settling took (0 when read from the cache).

    Raises
    ------
    ParameterError
        For a setting :func:`check` refuses.
    DynamicTetherError
        If moordyn cannot be imported or MoorDyn refuses the line;
        :class:`TetherUnstableError` if it goes unstable or does not settle.
    """

    def __init__(self, cfg: DynamicTetherConfig, x0: float, depth0: float, U0: float,
                 cache: Path | None = None, towed: tuple[float, float] | None = None) -> None:
        problem = moordyn_problem()
        if problem is not None:
            raise DynamicTetherError(problem)
        import cmoordyn
        import moordyn

        self._md, self._cmd = moordyn, cmoordyn
        self.cfg, self._towed = cfg, towed
        check(cfg, math.hypot(x0, depth0))
        chord = min(math.hypot(x0, depth0), SLACK_START * cfg.L_c)
        self.x0 = x0
        self.x_rov = math.sqrt(max(chord**2 - depth0**2, 0.0))  # m, at the start
        self.u_rov = 0.0
        self._free = False  # towed: the horizontal motion is integrated
        self._X = 0.0  # m, how far the stern has moved forward through the water
        self._U = U0
        self._md_t = 0.0  # s, MoorDyn's own clock
        self.t = 0.0
        self.T_max, self._max_node = 0.0, None
        # MoorDyn reads its input when it is created and opens its (empty: outputs off)
        # output file when it is initialized: the folder goes right after, so that
        # nothing is left behind whatever later ends the process.
        with tempfile.TemporaryDirectory(prefix="rov-moordyn-") as folder:
            path = Path(folder) / "tether.txt"
            path.write_text(_input_file(cfg, self.x_rov, -depth0))
            with _quiet_stdout():
                self._sys = moordyn.Create(str(path))
            if self._sys is None:
                raise DynamicTetherError("MoorDyn could not read its input file")
            try:
                moordyn.SetVerbosity(self._sys, moordyn.LEVEL_ERR)
                self._line = cmoordyn.get_line(self._sys, 1)
                if moordyn.Init_NoIC(self._sys, *self._ends(depth0, 0.0)) != 0:
                    raise DynamicTetherError("MoorDyn's initialization failed")
            except BaseException:
                self.close()
                raise
        key = self._key(x0, depth0, U0, towed)
        try:
            if not self._load(cache, key):
                self.settle_time = self._settle(depth0)
                self._store(cache, key)
            else:
                self.settle_time = 0.0
        except BaseException:  # a stop signal too: MoorDyn's system goes now, not at exit
            self.close()
            raise
        self._free = towed is not None

    def _key(self, x0: float, depth0: float, U0: float, towed) -> str:
        text = json.dumps({"cfg": self.cfg.__dict__, "x0": x0, "depth0": depth0, "U0": U0,
                           "towed": towed,
                           "moordyn": _moordyn_version(),
                           "code": _CODE}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:32]

    def _ends(self, depth: float, v: float) -> tuple[list[float], list[float]]:
        """Positions and speeds of the two coupled points for the ROV at ``depth`` (m)
        moving up at ``v`` (m/s)."""
        X, U = self._X, self._U
        return ([-X, 0.0, 0.0, self.x_rov - X, 0.0, -depth],
                [-U, 0.0, 0.0, self.u_rov - U, 0.0, v])

    def _step(self, depth: float, v: float, H: float) -> None:
        pos, vel = self._ends(depth, v)
        try:
            f = self._md.Step(self._sys, pos, vel, self._md_t, H)
        except RuntimeError as exc:
            raise TetherUnstableError(
                f"the dynamic tether went unstable at t = {self.t:.6g} s (MoorDyn: {exc}); "
                f"try a smaller tether_dt (now {self.cfg.dt:g} s) or more segments") from None
        self._md_t += H
        self._X += self._U * H
        self.F_x, self.F_c = f[3], f[5]
        self.T_max = self._cmd.line_get_max_tension(self._line)
        self._max_node = None  # MoorDyn's own tensions are current again
        if self._free:  # semi-implicit Euler: stable for the line's stiffness at <= 10 ms
            c_x, m_x = self._towed
            w = self._U - self.u_rov
            self.u_rov += H * (self.F_x + c_x * abs(w) * w) / m_x
            self.x_rov += H * self.u_rov
        if not (math.isfinite(self.F_c) and math.isfinite(self.F_x)
                and abs(self.F_c) + abs(self.F_x) < FORCE_LIMIT):
            raise TetherUnstableError(
                f"the dynamic tether went unstable at t = {self.t:.6g} s (force on the ROV "
                f"{self.F_c:.6g} N): try a smaller tether_dt (now {self.cfg.dt:g} s)")

    def _settle(self, depth0: float) -> float:
        last, t = None, 0.0
        per_second = round(1.0 / SETTLE_STEP)
        start = self.x_rov
        while t < SETTLE_MAX:
            for k in range(per_second):  # the end moves out smoothly to x0, then stays
                if t < SETTLE_RAMP:
                    r = (t + (k + 1) * SETTLE_STEP) / SETTLE_RAMP
                    self.x_rov = start + (self.x0 - start) * r * r * (3.0 - 2.0 * r)
                self._step(depth0, 0.0, SETTLE_STEP)
            t += 1.0
            if t <= SETTLE_RAMP:
                continue
            self._free = self._towed is not None
            if last is not None and abs(self.F_c - last) < SETTLE_TOL * max(abs(self.F_c), 1.0):
                return t
            last = self.F_c
        raise TetherUnstableError(
            f"the dynamic tether did not settle at rest in {SETTLE_MAX:g} s of line time "
            f"(force on the ROV still changing: {last:.6g} -> {self.F_c:.6g} N)")

    def _load(self, cache: Path | None, key: str) -> bool:
        if cache is None:
            return False
        # MoorDyn parses the state file itself: it gets only bytes whose SHA-256 the
        # checked record holds, from a private copy (not a path someone else controls).
        record = read_entry(cache / f"{key}.json")
        data = read_regular(cache / f"{key}.state")
        try:
            if (record is None or data is None
                    or record["state_sha256"] != hashlib.sha256(data).hexdigest()):
                return False
            values = [float(record[k]) for k in ("t", "X", "x_rov", "u_rov", "F_c", "F_x",
                                                 "T_max")]
            node = int(record["max_node"])
            if not all(map(math.isfinite, values)) or not 0 <= node <= self.cfg.segments:
                return False
            with tempfile.TemporaryDirectory(prefix="rov-moordyn-") as folder:
                private = Path(folder) / "settled.state"
                private.write_bytes(data)
                self._md.LoadState(self._sys, str(private))
        except (OSError, ValueError, RuntimeError, KeyError, TypeError):
            return False
        self._md_t, self._X, self.x_rov, self.u_rov, self.F_c, self.F_x, T_max = values
        # A loaded state brings the nodes back, not MoorDyn's tensions (those come with
        # the next step): the settled line's, kept beside it, stand in until then.
        self.T_max, self._max_node = T_max, node
        return True

    def _store(self, cache: Path | None, key: str) -> None:
        if cache is None:
            return
        with contextlib.suppress(OSError, RuntimeError):
            with tempfile.TemporaryDirectory(prefix="rov-moordyn-") as folder:
                private = Path(folder) / "settled.state"
                self._md.SaveState(self._sys, str(private))
                data = private.read_bytes()
            write_atomically(cache / f"{key}.state", lambda tmp: Path(tmp).write_bytes(data))
            write_entry(cache / f"{key}.json", {
                "t": self._md_t, "X": self._X, "F_c": self.F_c, "F_x": self.F_x,
                "x_rov": self.x_rov, "u_rov": self.u_rov, "T_max": self.T_max,
                "max_node": self._node_of_max(),
                "state_sha256": hashlib.sha256(data).hexdigest()})

    def _node_of_max(self) -> int:
        """The node (0 at the stern) of the largest tension."""
        if self._max_node is not None:
            return self._max_node
        n = self.cfg.segments
        tensions = [math.hypot(*self._cmd.line_get_node_ten(self._line, i)) for i in range(n + 1)]
        return max(range(n + 1), key=tensions.__getitem__)

    def where_max(self) -> str:
        """Where along the line the largest tension is, in words."""
        n, i = self.cfg.segments, self._node_of_max()
        if i == 0:
            return "at the stern (the tow point)"
        if i == n:
            return "at the ROV"
        return f"at node {i} of {n} from the stern ({i * self.cfg.L_c / n:.3g} m along the line)"

    def set_flow(self, U: float) -> None:
        """The flow speed past the system from now on (m/s)."""
        self._U = U

    def advance(self, H: float, depth: float, v: float) -> float:
        """Move the ROV end over ``H`` (s) from ``depth`` (m) at speed ``v`` (m/s, up);
        returns the vertical force on the ROV at the step's end (N, up).

        Raises
        ------
        TetherUnstableError
            If MoorDyn fails or its force is non-finite or absurd.
        """
        # A whole number of picoseconds: a host that takes each step as t_(k+1) - t_k
        # (fmusim) passes 1 ms give or take a few ulps, and MoorDyn, which steps what is left
        # of H down to zero, then takes one more step of 1e-18 s: 6.5e-6 m in a second.
        H = round(H, 12) or H  # (a step below half a picosecond is the line's to refuse)
        self._step(depth, v, H)
        self.t += H
        return self.F_c

    def close(self) -> None:
        """Free MoorDyn's system (the line's handle first: it points into it)."""
        self._line = None
        if getattr(self, "_sys", None) is not None:
            self._md.Close(self._sys)
            self._sys = None

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


def _moordyn_version() -> str:
    """The installed moordyn's version (a saved state is MoorDyn's own binary layout)."""
    import importlib.metadata

    try:
        return importlib.metadata.version("moordyn")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


_CODE = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
