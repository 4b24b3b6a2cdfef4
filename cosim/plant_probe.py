"""alpha_2 of a black-box plant FMU, by probing it: ``tune --plant-fmu``.

The law needs ``d y''/d u`` over the operating domain (criterion 13). For a plant FMU
nobody has the equations of, it is measured: the plant is initialized at a speed ``v``
(through its start-speed parameter), and stepped once by ``H`` with its input at ``u -
du`` and at ``u + du`` from that same state (restored with fmi2SetFMUstate where the FMU
offers it, else initialized afresh). Over one step ``y(H) = y0 + v H + y'' H^2 / 2 +
O(H^3)``, so

    D(H) = (y(H; u + du) - y(H; u - du)) / (du H^2)

is ``d y''/d u`` up to a term linear in ``H`` (the speed the input itself builds up, and
what that changes). The probe takes it at ``H`` and ``H / 2`` and extrapolates (Richardson:
``2 D(H/2) - D(H)``, exact for the linear term); ``|D(H) - D(H/2)|``, the size of what was
removed, is reported as the probe's error bound, with the largest relative one over all
points. ``du`` is central (the map's curvature in u cancels) and small against the input's
range (1e-4 of it): the output differences stay 1e7 times above double rounding on a plant
of metres. A point at an end of the domain's u (or of the input's declared range) is
taken one-sided, never beyond it.

The extremes then come from :func:`regulator.tuning.alpha2_over` (a grid, an optimiser,
the edges), exactly as for the white-box model.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError, FmuError
from cosim.fmi.instance import FmuInstance, describe
from regulator.tuning import Alpha2Range, Domain, alpha2_over

__all__ = ["Probe", "ProbeReport", "ProbeSettings", "probe_alpha2"]

#: The input's step about each point, as a share of its declared range (or of 2 when it
#: declares none, the law's [-1, 1]).
DU_SHARE = 1e-4
#: States kept, one a speed (the optimiser returns to speeds it tried before).
_STATES_KEPT = 64


@dataclass(frozen=True)
class ProbeSettings:
    """What to probe and how.

    Attributes
    ----------
    input, output : str
        The plant's control input (1) and its position output (m), ``y`` positive up.
    speed : str or None
        The parameter that sets its initial speed (m/s); None: probe at the speed it
        starts with only, whatever the domain's v range.
    parameters : dict
        Parameter values set before initialization (name -> value as text or number).
    step : float or None
        The probe's step ``H`` (s); default ten of the FMU's default experiment's step
        (10 ms when it gives none).
    """

    input: str = "u"
    output: str = "y"
    speed: str | None = "v0"
    parameters: dict[str, Any] = field(default_factory=dict)
    step: float | None = None


@dataclass(frozen=True)
class ProbeReport:
    """alpha_2's extremes as probed, and how."""

    range: Alpha2Range
    method: str  # "FMU state" or "fresh initialization"
    step_s: float
    du: float
    error_bound: float  # 1, the largest |D(H) - D(H/2)| / |D| met
    probes: int  # points probed


class Probe:
    """An initialized plant FMU that answers ``dydu(u, v)`` (see the module's docstring).

    Use as a context manager: the instance and its extraction folder go at the end,
    whatever ends it.
    """

    def __init__(self, path: Path, settings: ProbeSettings) -> None:
        self.path = Path(path)
        self.settings = settings
        self.md = describe(self.path)  # FmuError: not co-simulation, not an FMU...
        variables = {v.name: v for v in self.md.modelVariables}
        for name, role, causality in ((settings.input, "--input", "input"),
                                      (settings.output, "--output", "output")):
            v = variables.get(name)
            if v is None or v.causality != causality or v.type != "Real":
                have = sorted(x.name for x in self.md.modelVariables
                              if x.causality == causality and x.type == "Real")
                raise ConfigError(f"{role} {name}: {self.path.name} has no Real {causality} of "
                                  f"that name; its Real {causality}s: {', '.join(have) or 'none'}")
        if settings.speed is not None and (
                settings.speed not in variables
                or variables[settings.speed].causality != "parameter"):
            params = sorted(x.name for x in self.md.modelVariables if x.causality == "parameter")
            raise ConfigError(f"--speed-parameter {settings.speed}: {self.path.name} has no "
                              f"parameter of that name; its parameters: {', '.join(params)}")
        self.parameters = _typed(settings.parameters, variables, self.path.name)
        u = variables[settings.input]
        lo = float(u.min) if u.min is not None else -math.inf
        hi = float(u.max) if u.max is not None else math.inf
        self.u_bounds = (lo, hi)
        span = hi - lo if math.isfinite(hi - lo) else 2.0
        self.du = DU_SHARE * span
        de = self.md.defaultExperiment
        own = float(de.stepSize) if de is not None and de.stepSize else 1e-3
        self.H = settings.step if settings.step is not None else 10.0 * own
        if not (math.isfinite(self.H) and self.H > 0.0):
            raise ConfigError(f"--probe-step {self.H!r} s is invalid: valid is (0, inf)")
        self.t0 = float(de.startTime) if de is not None and de.startTime else 0.0
        self.uses_state = bool(self.md.coSimulation.canGetAndSetFMUstate)
        self.error_bound = 0.0
        self.probes = 0
        self._inst: FmuInstance | None = None
        self._states: OrderedDict[float, Any] = OrderedDict()

    def __enter__(self) -> Probe:
        self._inst = FmuInstance(self.path, "probe", self.md)
        try:
            self._start(None)
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Free the kept states and the instance (idempotent)."""
        inst, self._inst = self._inst, None
        if inst is None:
            return
        slave = inst._slave
        for state in self._states.values():
            if slave is not None:
                try:
                    slave.freeFMUstate(state)
                except Exception:  # fmpy raises plain Exceptions; the instance goes next
                    pass
        self._states.clear()
        inst.close()

    # -- the plant at a speed ---------------------------------------------------------------
    def _params(self, v: float | None) -> dict[str, Any]:
        out = dict(self.parameters)
        if v is not None and self.settings.speed is not None:
            out[self.settings.speed] = v
        return out

    def _start(self, v: float | None) -> None:
        """The instance initialized at speed ``v`` (its own start speed for None): reset
        and initialized again, or a fresh instance where fmi2Reset fails."""
        inst = self._inst
        if inst._slave is not None:
            try:
                inst.reinitialize(self.t0, self._params(v))
                return
            except FmuError:
                inst.close()
                inst = self._inst = FmuInstance(self.path, "probe", self.md)
        inst.instantiate(self.t0, self._params(v))

    def _at(self, v: float) -> None:
        """The instance in the state of speed ``v``, as initialized."""
        key = float(v)
        slave = self._inst._slave
        if self.uses_state and key in self._states:
            slave.setFMUstate(self._states[key])
            self._states.move_to_end(key)
            return
        self._start(key if self.settings.speed is not None else None)
        if self.uses_state:
            slave = self._inst._slave
            try:
                self._states[key] = slave.getFMUstate()
            except Exception:  # declared, but refused here (RovPlant's dynamic tether)
                self.uses_state = False
                return
            if len(self._states) > _STATES_KEPT:
                _, old = self._states.popitem(last=False)
                slave.freeFMUstate(old)

    def _y_after(self, u: float, v: float, H: float) -> float:
        inst, s = self._inst, self.settings
        self._at(v)
        slave = inst._slave
        slave.setReal([inst.vr(s.input)], [u])
        slave.doStep(self.t0, H)
        return slave.getReal([inst.vr(s.output)])[0]

    def dydu(self, u: float, v: float) -> float:
        """d y''/d u at control ``u`` (1) and speed ``v`` (m/s), extrapolated (Richardson);
        raises FmuError naming the point if the FMU fails there."""
        lo, hi = self.u_bounds
        a, b = max(u - self.du, lo), min(u + self.du, hi)
        try:
            def d(H: float) -> float:
                return (self._y_after(b, v, H) - self._y_after(a, v, H)) / (
                    0.5 * (b - a) * H * H)
            coarse, fine = d(self.H), d(0.5 * self.H)
        except FmuError:
            raise
        except Exception as exc:  # fmpy raises plain Exceptions for a failed call
            log = " | ".join(self._inst.log[-3:]) if self._inst is not None else ""
            raise FmuError(f"{self.path.name}: the probe at u = {u:.6g}, v = {v:.6g} m/s "
                           f"failed: {exc}" + (f"; FMU log: {log}" if log else "")) from None
        self.probes += 1
        best = 2.0 * fine - coarse
        if best != 0.0 and math.isfinite(best):
            self.error_bound = max(self.error_bound, abs(coarse - fine) / abs(best))
        return best


def _typed(values: dict[str, Any], variables: dict, where: str) -> dict[str, Any]:
    """``values`` converted to their variables' FMI types; ConfigError naming a name or
    value the FMU does not take."""
    out = {}
    for name, raw in values.items():
        v = variables.get(name)
        if v is None or v.causality != "parameter":
            params = sorted(n for n, x in variables.items() if x.causality == "parameter")
            raise ConfigError(f"--set {name}: {where} has no parameter of that name; its "
                              f"parameters: {', '.join(params)}")
        text = str(raw).strip()
        try:
            if v.type == "Real":
                out[name] = float(text)
            elif v.type in ("Integer", "Enumeration"):
                out[name] = int(text)
            elif v.type == "Boolean":
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                out[name] = text.lower() in ("true", "1")
            else:
                out[name] = text
        except ValueError:
            raise ConfigError(f"--set {name}={text}: not a {v.type} value") from None
    return out


def probe_alpha2(path: Path, settings: ProbeSettings, domain: Domain | None = None,
                 n_u: int = 24, n_v: int = 21) -> ProbeReport:
    """alpha_2's extremes of the plant FMU at ``path`` over ``domain`` (the paper's by
    default), with how they were probed.

    Raises
    ------
    ConfigError
        For an input, output, speed parameter or ``--set`` the FMU does not have, or a
        domain that is not one.
    FmuError
        If the FMU is not a co-simulation FMU, cannot be loaded, or fails a probe.
    regulator.tuning.InfeasibleTuningError
        If d y''/d u vanishes or changes sign in the domain.
    """
    domain = domain if domain is not None else Domain()
    domain.validate()
    with Probe(path, settings) as probe:
        # Never beyond the domain's own u either: a plant whose input declares no range
        # may clamp it (RovPlant does, at +-1), and a one-sided difference there halves.
        lo, hi = probe.u_bounds
        probe.u_bounds = (max(lo, min(a for a, _ in domain.u_ranges)),
                          min(hi, max(b for _, b in domain.u_ranges)))
        # Without a speed parameter every v is the start speed: three grid columns, alike.
        found = alpha2_over(probe.dydu, domain, n_u=n_u,
                            n_v=n_v if settings.speed is not None else 3)
        return ProbeReport(found, "FMU state" if probe.uses_state else "fresh initialization",
                           probe.H, probe.du, probe.error_bound, probe.probes)
