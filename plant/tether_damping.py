"""The quasi-static tether's speed terms, measured on the dynamic line (tether_model = 2).

In motion a lumped-mass line's vertical force on the ROV differs from the quasi-static
one mostly by terms in the ROV's vertical speed: a damping, odd in the speed, and the
line's own extra drag when it is dragged through the water either way, even in it. They
follow the speed with a lag (the line's shape takes its time to form)::

    F_c = F_qs(d) - c(d) w + q(d) w^2,    tau w' = v - w        (v up, d the depth)

Both are measured here on MoorDyn (:mod:`plant.tether_dynamic`): the ROV end is driven
down through the depth range at a constant :data:`SPEED`, and in a second run up
through it, each after :data:`RUN_IN` seconds of the same motion (the line's memory of
the start is 5-10 s); at each depth of the grid the two forces give

    c(d) = (F_down(d) - F_up(d)) / (2 SPEED)
    q(d) = ((F_down(d) + F_up(d)) / 2 - F_qs(d)) / SPEED^2

Between the grid's depths both are linear, beyond them constant. The lag ``tau`` comes
from a third run: the end driven along ``d0 + A sin(2 pi t / PERIOD)`` about the initial
depth, with the speed's amplitude ``A 2 pi / PERIOD = SPEED``; over one period after
:data:`RUN_IN` seconds, the force less the unlagged model's ``F_qs(d) - c(d) v + q(d) v^2``
has a part in phase with ``d - d0``, which a lag ``tau`` of ``-c v`` makes
``c tau v' = c tau omega^2 (d - d0)``. The measurement costs about 150 s of line time
(about 16 s of wall time); the result is kept in the tether cache's
folder (``damping/``), keyed by everything that sets it, with a checksum of its
numbers, as the tables are (:mod:`plant.tether_cache`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from plant.tether_cache import cache_root, read_entry, write_entry
from plant.tether_dynamic import (
    DynamicTether,
    DynamicTetherConfig,
    DynamicTetherError,
    moordyn_problem,
    settled_cache,
)

__all__ = ["HALF_RANGE", "PERIOD", "RUN_IN", "SPEED", "DampingTable", "cached_damping",
           "measure", "oscillate"]

#: m/s, about the speeds of the harmonic task (0.3-0.4 m/s): at 10 m the damping is
#: 207.7 / 209.0 / 210.1 N s/m at 0.1 / 0.3 / 0.4 m/s, but the even term is not quite
#: quadratic at low speed (q = 98 / 135 / 142 / 144 N s^2/m^2 at 0.1 / 0.2 / 0.3 / 0.4 m/s)
SPEED = 0.3
#: s of the motion before the first depth of the grid: the line forgets its start in 5-10 s
#: (with 20 s, c at 5-12.5 m is the same to 0.01 N s/m)
RUN_IN = 10.0
HALF_RANGE = 5.0  # m, the grid spans the initial depth +- this (within the line's reach)
#: s, the period of the motion that measures the lag: the paper's harmonic task's, the
#: band the vehicle works in (a first-order lag fits it: at 200 s the lag the line shows
#: is 0.46 s against 0.81 s at 50 s, on a miss ten times smaller; docs/model.md)
PERIOD = 50.0
GRID_STEP = 0.5  # m
STEP = 1e-3  # s, the ends' communication step


@dataclass(frozen=True)
class DampingTable:
    """``c(d)`` and ``q(d)`` on a depth grid, and the lag of the force they make.

    Attributes
    ----------
    depths : tuple of float
        Depths of the grid (m, increasing).
    c : tuple of float
        The damping there (N s/m; the force changes by ``-c v``).
    q : tuple of float
        The even term there (N s^2/m^2; the force changes by ``+q v^2``).
    tau : float
        The lag (s, >= 0) with which these terms follow the speed: they act on ``w``,
        ``tau w' = v - w`` (0: on ``v`` itself).
    """

    depths: tuple[float, ...]
    c: tuple[float, ...]
    q: tuple[float, ...]
    tau: float = 0.0

    def _at(self, values: tuple[float, ...], depth: float) -> float:
        d = self.depths
        if depth <= d[0]:
            return values[0]
        if depth >= d[-1]:
            return values[-1]
        i = min(int((depth - d[0]) / (d[1] - d[0])), len(d) - 2)
        f = (depth - d[i]) / (d[i + 1] - d[i])
        return values[i] + f * (values[i + 1] - values[i])

    def speed_force(self, depth: float, v: float) -> float:
        """The speed terms ``-c v + q v^2`` (N) at ``depth`` (m) and speed ``v`` (m/s, up;
        the lagged ``w`` in the model): linear in depth between the grid's depths,
        constant beyond them."""
        return (self._at(self.q, depth) * v - self._at(self.c, depth)) * v

    def damping_at(self, depth: float) -> float:
        """``c`` (N s/m) at ``depth`` (m)."""
        return self._at(self.c, depth)


def _grid(depth0: float, reach: float) -> list[float]:
    # The descent starts RUN_IN seconds above the grid, below the surface.
    lo = max(SPEED * RUN_IN + GRID_STEP, depth0 - HALF_RANGE)
    hi = min(depth0 + HALF_RANGE, reach)
    n = max(2, math.floor((hi - lo) / GRID_STEP + 1e-9) + 1)
    return [lo + i * GRID_STEP for i in range(n)]


def measure(cfg: DynamicTetherConfig, table, depth0: float, U: float,
            towed: tuple[float, float] | None, reach: float) -> DampingTable:
    """Measure ``c(d)`` and ``q(d)`` on the grid around ``depth0`` (m), and the lag, for the line
    ``cfg`` in the flow ``U`` (m/s); ``table`` is the quasi-static table of the same line
    (:class:`plant.tether.TetherTable`: the ROV's horizontal distance at rest and
    ``F_qs``), ``towed`` as :class:`plant.tether_dynamic.DynamicTether` takes it,
    ``reach`` the deepest depth (m) the grid may go to.

    Raises
    ------
    plant.tether_dynamic.DynamicTetherError
        If moordyn cannot run the line.
    """
    grid = _grid(depth0, reach)
    runs = []
    for v in (-SPEED, SPEED):  # down (v is up, the depth grows), then up
        first = grid[0] if v < 0 else grid[-1]
        start = min(first + v * RUN_IN, reach)  # RUN_IN seconds before the grid's first depth
        line = DynamicTether(cfg, table.offset(start), start, U, towed=towed,
                             cache=settled_cache())
        try:
            forces, depth, k = {}, start, 0
            targets = grid if v < 0 else grid[::-1]
            j = 0
            while j < len(targets):
                depth = start - v * k * STEP
                F = line.advance(STEP, depth, v)
                k += 1
                reached = start - v * k * STEP  # where the end is at the step's end
                while j < len(targets) and ((v < 0 and reached >= targets[j])
                                            or (v > 0 and reached <= targets[j])):
                    forces[targets[j]] = F
                    j += 1
        finally:
            line.close()
        runs.append(forces)
    down, up = runs
    found = DampingTable(
        tuple(grid), tuple((down[d] - up[d]) / (2.0 * SPEED) for d in grid),
        tuple((0.5 * (down[d] + up[d]) - table.force(d)) / SPEED**2 for d in grid))
    centre, amplitude = _oscillation(grid, depth0)
    omega = 2.0 * math.pi / PERIOD
    rows = oscillate(cfg, table, centre, amplitude, U, towed, RUN_IN + PERIOD)
    rows = rows[round(RUN_IN / STEP):]  # one period, once the line has forgotten its start
    # Over a whole period d - d0 is orthogonal to v, to (d - d0)^2 and to a constant: its
    # coefficient alone is the least-squares one.
    num = sum((F - table.force(x) - found.speed_force(x, v)) * (x - centre) for x, v, F in rows)
    den = sum((x - centre) ** 2 for x, _, _ in rows)
    c = found.damping_at(centre)
    tau = num / den / (c * omega * omega) if c > 0.0 else 0.0  # no damping, nothing lags
    return replace(found, tau=max(tau, 0.0))


def _oscillation(grid: list[float], depth0: float) -> tuple[float, float]:
    """Centre and amplitude (m) of the lag's motion: speed amplitude :data:`SPEED`, inside
    the grid, about ``depth0`` where the grid allows."""
    amplitude = min(SPEED * PERIOD / (2.0 * math.pi), 0.5 * (grid[-1] - grid[0]))
    return min(max(depth0, grid[0] + amplitude), grid[-1] - amplitude), amplitude


def oscillate(cfg: DynamicTetherConfig, table, centre: float, amplitude: float, U: float,
              towed: tuple[float, float] | None, duration: float, period: float = PERIOD,
              cache=None) -> list[tuple[float, float, float]]:
    """Drive the line's ROV end along ``centre + amplitude sin(2 pi t / period)`` (depth,
    m; t in s) from rest there for ``duration`` (s), and return ``(depth, speed up,
    force)`` (m, m/s, N) at the end of each 1 ms step (the end moves at that speed over
    it). ``cache`` is the settled-state folder (default: the tether cache's)."""
    if cache is None:
        cache = settled_cache()
    omega = 2.0 * math.pi / period
    line = DynamicTether(cfg, table.offset(centre), centre, U, towed=towed, cache=cache)
    rows = []
    try:
        x0 = centre
        for k in range(1, round(duration / STEP) + 1):
            x = centre + amplitude * math.sin(omega * k * STEP)
            v = (x0 - x) / STEP
            rows.append((x, v, line.advance(STEP, x0, v)))  # the force at the step's end, at x
            x0 = x
    finally:
        line.close()
    return rows


def _entry(cfg: DynamicTetherConfig, depth0: float, U: float, towed, reach: float) -> str:
    text = json.dumps({"cfg": asdict(cfg), "depth0": depth0, "U": U, "towed": towed,
                       "reach": reach, "code": _CODE, "speed": SPEED, "run_in": RUN_IN,
                       "period": PERIOD},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:32] + ".json"


def cached_damping(cfg: DynamicTetherConfig, table, depth0: float, U: float,
                   towed: tuple[float, float] | None, reach: float) -> DampingTable:
    """:func:`measure`'s table, from the cache when it holds a good one (and kept there).

    Raises
    ------
    plant.tether_dynamic.DynamicTetherError
        If it must be measured and moordyn cannot run the line.
    """
    root = cache_root()
    path = root / "damping" / _entry(cfg, depth0, U, towed, reach) if root is not None else None
    record = read_entry(path) if path is not None else None
    if record is not None:
        with contextlib.suppress(ValueError, KeyError, TypeError):
            found = DampingTable(*(tuple(float(x) for x in record[k])
                                   for k in ("depths", "c", "q")), tau=float(record["tau"]))
            if (len(found.depths) == len(found.c) == len(found.q) >= 2
                    and found.depths == tuple(_grid(depth0, reach))
                    and all(math.isfinite(x) for x in (*found.c, *found.q, found.tau))
                    and found.tau >= 0.0):
                return found
    problem = moordyn_problem()
    if problem is not None:  # measured on the dynamic line: say why it cannot be
        raise DynamicTetherError(
            f"the damped quasi-static tether (tether_model = 2) measures its speed damping "
            f"once on the dynamic line: {problem}")
    found = measure(cfg, table, depth0, U, towed, reach)
    if path is not None:
        write_entry(path, asdict(found))
    return found


#: In an FMU this module is ``<bundle>.plant.tether_damping``: its imports name the
#: bundle, which the hash leaves out, so that an FMU and the source tree share entries.
_BUNDLE = __name__.removesuffix("plant.tether_damping")
_CODE = hashlib.sha256(b"".join(
    Path(m).read_bytes().replace(f"from {_BUNDLE}".encode(), b"from ")
    for m in (__file__, Path(__file__).with_name("tether_dynamic.py")))).hexdigest()[:16]
