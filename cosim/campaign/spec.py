"""What a campaign runs: scenarios x regulators x samples of the uncertain parameters.

Given on the command line or in a TOML file (``campaigns/*.toml``)::

    --vary plant.m_payload=uniform:0:60     uniform on [LO, HI]
    --vary plant.eta_T=normal:0.9:0.05      normal, MEAN and SD
    --vary plant.L_c=choice:50,60,70        one of the values, equally likely
    --vary run.noise_std=fixed:0.02         one value (not a dimension of the design)
    --derive plant.W_payload=3.107*plant.m_payload    a factor times a varied parameter

Targets are ``plant.NAME`` and ``regulator.NAME`` (any FMU parameter) and ``run.noise_std``
(the measurement noise of the master, m). The names and ranges are checked against the
FMUs' model descriptions by :func:`check_against`, before anything runs.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError

__all__ = [
    "DESIGNS",
    "KINDS",
    "TARGETS",
    "CampaignSpec",
    "Derived",
    "Distribution",
    "check_against",
    "content_hash",
    "load_spec",
    "parse_derive",
    "parse_vary",
]

KINDS = ("uniform", "normal", "choice", "fixed")
DESIGNS = ("lhs", "sobol", "random")
#: What a ``--vary`` may name: an FMU's parameter, or the master's measurement noise.
TARGETS = ("plant", "regulator", "run")
RUN_PARAMETERS = {"noise_std": ("m", 0.0, None)}  # name -> (unit, min, max)


@dataclass(frozen=True)
class Distribution:
    """One uncertain parameter and how it is sampled.

    Attributes
    ----------
    target : str
        ``"plant.NAME"``, ``"regulator.NAME"`` or ``"run.noise_std"``.
    kind : {"uniform", "normal", "choice", "fixed"}
        The distribution.
    args : tuple of float
        ``(lo, hi)``, ``(mean, sd)``, the choices, or ``(value,)``.
    """

    target: str
    kind: str
    args: tuple[float, ...]

    @property
    def fmu(self) -> str:
        """``"plant"``, ``"regulator"`` or ``"run"``."""
        return self.target.partition(".")[0]

    @property
    def name(self) -> str:
        """The parameter's name in its FMU."""
        return self.target.partition(".")[2]

    @property
    def is_dimension(self) -> bool:
        """Whether it takes a coordinate of the design (all but ``fixed``)."""
        return self.kind != "fixed"

    def value(self, q: float) -> float:
        """The value at quantile ``q`` in [0, 1) of the design's coordinate."""
        if self.kind == "uniform":
            lo, hi = self.args
            return lo + q * (hi - lo)
        if self.kind == "normal":
            from scipy.stats import norm

            mean, sd = self.args
            return float(norm.ppf(min(max(q, 1e-12), 1 - 1e-12), loc=mean, scale=sd))
        if self.kind == "choice":
            return self.args[min(int(q * len(self.args)), len(self.args) - 1)]
        return self.args[0]

    def support(self) -> tuple[float, float]:
        """The smallest and largest values it can give (infinite for the normal)."""
        if self.kind == "normal":
            return -math.inf, math.inf
        return min(self.args), max(self.args)

    def text(self) -> str:
        """The ``--vary`` text."""
        sep = "," if self.kind == "choice" else ":"
        return f"{self.target}={self.kind}:" + sep.join(f"{a:g}" for a in self.args)


@dataclass(frozen=True)
class Derived:
    """A parameter set to ``factor`` times a varied one (e.g. a payload's wet weight)."""

    target: str
    factor: float
    source: str

    def text(self) -> str:
        """The ``--derive`` text."""
        return f"{self.target}={self.factor:g}*{self.source}"


def content_hash(obj: Any, length: int = 16) -> str:
    """Hex SHA-256 of ``obj`` as canonical JSON (sorted keys), first ``length`` digits:
    the ids of campaigns and runs."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:length]


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{what}: {text!r} is not a finite number")
    return value


def _target(text: str, what: str) -> str:
    fmu, dot, name = text.strip().partition(".")
    if not dot or not name or fmu not in TARGETS:
        raise ConfigError(f"{what}: {text.strip()!r} is not FMU.NAME with FMU one of "
                          f"{', '.join(TARGETS)}")
    if fmu == "run" and name not in RUN_PARAMETERS:
        raise ConfigError(f"{what}: run has no parameter {name!r}; valid: "
                          f"{', '.join(RUN_PARAMETERS)}")
    return f"{fmu}.{name}"


def parse_vary(item: str) -> Distribution:
    """``"plant.m_payload=uniform:0:60"`` -> :class:`Distribution` (ConfigError if malformed)."""
    what = f"--vary {item!r}"
    target, sep, dist = item.partition("=")
    if not sep:
        raise ConfigError(f"{what} is malformed: expected FMU.NAME=KIND:ARGS, e.g. "
                          "plant.m_payload=uniform:0:60")
    target = _target(target, what)
    kind, _, rest = dist.strip().partition(":")
    if kind not in KINDS:
        raise ConfigError(f"{what}: unknown distribution {kind!r}; valid: {', '.join(KINDS)}")
    parts = rest.split("," if kind == "choice" else ":") if rest else []
    args = tuple(_number(p, what) for p in parts)
    want = {"uniform": 2, "normal": 2, "fixed": 1}.get(kind)
    if want is not None and len(args) != want:
        form = {"uniform": "uniform:LO:HI", "normal": "normal:MEAN:SD", "fixed": "fixed:V"}[kind]
        raise ConfigError(f"{what}: expected {form}")
    if kind == "uniform" and not args[0] < args[1]:
        raise ConfigError(f"{what}: the range [{args[0]:g}, {args[1]:g}] is empty or inverted; "
                          "valid is LO < HI")
    if kind == "normal" and not args[1] > 0:
        raise ConfigError(f"{what}: SD = {args[1]:g} is invalid: valid is (0, inf)")
    if kind == "choice" and len(args) < 2:
        raise ConfigError(f"{what}: expected choice:A,B,... with at least two values")
    return Distribution(target, kind, args)


def parse_derive(item: str) -> Derived:
    """``"plant.W_payload=3.107*plant.m_payload"`` -> :class:`Derived`."""
    what = f"--derive {item!r}"
    target, sep, expr = item.partition("=")
    factor, star, source = expr.partition("*")
    if not sep or not star:
        raise ConfigError(f"{what} is malformed: expected FMU.NAME=FACTOR*FMU.OTHER")
    return Derived(_target(target, what), _number(factor, what), _target(source, what))


@dataclass(frozen=True)
class CampaignSpec:
    """A whole campaign.

    Attributes
    ----------
    scenarios : tuple of str
        Scenario names (their task, plant changes and noise are the base of every run).
    controllers : tuple of str
        Regulator names; every regulator runs every sample (a paired comparison).
    vary : tuple of Distribution
        The uncertain parameters.
    derive : tuple of Derived
        Parameters set from varied ones.
    samples : int
        Samples of the uncertain parameters.
    design : {"lhs", "sobol", "random"}
        Latin hypercube, scrambled Sobol or plain random, by scipy.stats.qmc.
    seed : int
        Seed of the design.
    duration : float
        Simulated time of each run (s).
    dt : float
        Communication step (s).
    spec_overshoot : float
        Overshoot a run must not exceed to meet the spec (m).
    spec_settling : float
        Settling time a run must not exceed to meet the spec (s).
    """

    scenarios: tuple[str, ...] = ("step",)
    controllers: tuple[str, ...] = ("lfm", "lfm-exit", "pid")
    vary: tuple[Distribution, ...] = ()
    derive: tuple[Derived, ...] = ()
    samples: int = 10
    design: str = "lhs"
    seed: int = 0
    duration: float = 100.0
    dt: float = 0.001
    spec_overshoot: float = 0.05
    spec_settling: float = 20.0

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first invalid field (FMU names aside:
        :func:`check_against` checks those)."""
        from cosim.regulators import REGULATORS
        from cosim.study.scenarios import SCENARIOS

        for s in self.scenarios:
            if s not in SCENARIOS:
                raise ConfigError(f"unknown scenario {s!r}; valid: {', '.join(SCENARIOS)}")
        for c in self.controllers:
            if c not in REGULATORS:
                raise ConfigError(f"unknown controller {c!r}; valid: {', '.join(REGULATORS)}")
        if not self.scenarios or not self.controllers:
            raise ConfigError("a campaign needs at least one scenario and one controller")
        if not (isinstance(self.samples, int) and self.samples >= 1):
            raise ConfigError(f"samples = {self.samples!r} is invalid: valid are integers >= 1")
        if self.design not in DESIGNS:
            raise ConfigError(f"design {self.design!r} is invalid: valid are {', '.join(DESIGNS)}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ConfigError(f"seed = {self.seed!r} is invalid: valid are integers >= 0")
        for name in ("duration", "dt", "spec_overshoot", "spec_settling"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} = {value!r} is invalid: valid is (0, inf)")
        targets = [d.target for d in self.vary]
        dup = {t for t in targets if targets.count(t) > 1}
        if dup:
            raise ConfigError(f"--vary names {sorted(dup)} more than once")
        for d in self.derive:
            if d.source not in targets:
                raise ConfigError(f"--derive {d.text()!r}: {d.source} is not varied")
            if d.target in targets:
                raise ConfigError(f"--derive {d.text()!r}: {d.target} is varied too")

    @property
    def dimensions(self) -> tuple[Distribution, ...]:
        """The distributions that take a coordinate of the design."""
        return tuple(d for d in self.vary if d.is_dimension)

    @property
    def columns(self) -> tuple[str, ...]:
        """The parameter columns of the results: varied, then derived."""
        return tuple(d.target for d in self.vary) + tuple(d.target for d in self.derive)

    def as_dict(self) -> dict:
        """Plain data (JSON), the distributions as their ``--vary`` texts."""
        out = asdict(self)
        out["vary"] = [d.text() for d in self.vary]
        out["derive"] = [d.text() for d in self.derive]
        out["scenarios"], out["controllers"] = list(self.scenarios), list(self.controllers)
        return out

    @property
    def campaign_id(self) -> str:
        """Content hash of everything that decides the runs (not the spec thresholds)."""
        d = self.as_dict()
        d.pop("spec_overshoot")
        d.pop("spec_settling")
        return content_hash(d)


def load_spec(path: Path) -> dict:
    """The ``[campaign]`` table of a TOML file as keyword arguments of :class:`CampaignSpec`
    (``vary`` and ``derive`` parsed), ConfigError naming the file when it is malformed."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"--spec {path}: cannot be read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"--spec {path}: not valid TOML: {exc}") from None
    table = data.get("campaign")
    if not isinstance(table, dict):
        raise ConfigError(f"--spec {path}: no [campaign] table")
    known = set(CampaignSpec.__dataclass_fields__)
    unknown = set(table) - known
    if unknown:
        raise ConfigError(f"--spec {path}: unknown key(s) {sorted(unknown)}; valid: "
                          f"{', '.join(sorted(known))}")
    out = dict(table)
    try:
        out["vary"] = tuple(parse_vary(f"{k}={v}") for k, v in table.get("vary", {}).items())
        out["derive"] = tuple(parse_derive(f"{k}={v}") for k, v in table.get("derive", {}).items())
    except (ConfigError, AttributeError) as exc:
        raise ConfigError(f"--spec {path}: {exc}") from None
    for key in ("scenarios", "controllers"):
        if key in out:
            out[key] = tuple(out[key])
    return out


def check_against(spec: CampaignSpec, variables: dict[str, dict]) -> list[str]:
    """Check every varied and derived name against the FMUs' parameters.

    ``variables`` maps ``"plant"`` and ``"regulator"`` to name -> model variable (for the
    regulator, the parameters every regulator of the campaign has). Raises ConfigError
    for an unknown name (listing the valid ones) or a distribution whose whole support
    lies outside the declared range; returns warnings for one that can only partly
    sample outside it (those runs are recorded as failed).
    """
    warnings = []
    ranges = {f"run.{n}": (lo, hi) for n, (_, lo, hi) in RUN_PARAMETERS.items()}
    for fmu in ("plant", "regulator"):
        for name, v in variables.get(fmu, {}).items():
            lo = None if v.min is None else float(v.min)
            hi = None if v.max is None else float(v.max)
            ranges[f"{fmu}.{name}"] = (lo, hi)
    for target in [d.target for d in spec.vary] + [d.target for d in spec.derive] + \
            [d.source for d in spec.derive]:
        if target not in ranges:
            fmu = target.partition(".")[0]
            valid = sorted(n.partition(".")[2] for n in ranges if n.startswith(fmu + "."))
            raise ConfigError(f"{fmu} has no parameter {target.partition('.')[2]!r}; valid "
                              f"names: {', '.join(valid)}")
    for d in spec.vary:
        lo, hi = ranges[d.target]
        s_lo, s_hi = d.support()
        below = lo is not None and s_lo < lo
        above = hi is not None and s_hi > hi
        if not (below or above):
            continue
        valid = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
        if d.kind != "normal":
            raise ConfigError(f"--vary {d.text()}: can give values outside {d.target}'s valid "
                              f"range {valid}")
        warnings.append(f"--vary {d.text()}: the normal can sample outside {d.target}'s valid "
                        f"range {valid}; such runs are recorded as failed")
    return warnings
