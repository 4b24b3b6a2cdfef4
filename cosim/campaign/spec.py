"""What a campaign runs: scenarios x regulators x samples of the uncertain parameters.

Given on the command line or in a TOML file (``campaigns/*.toml``)::

    --vary plant.m_payload=uniform:0:60     uniform on [LO, HI]
    --vary plant.eta_T=normal:0.9:0.05      normal, MEAN and SD
    --vary plant.L_c=choice:50,60,70        one of the values, equally likely
    --vary run.noise_std=fixed:0.02         one value (not a dimension of the design)
    --derive plant.W_payload=3.107*plant.m_payload    a factor times a varied parameter

Targets are ``plant.NAME`` and ``regulator.NAME`` (any FMU parameter), ``run.noise_std``
(the measurement noise of the master, m) and ``run.zeta`` (the LFM law's h from criterion
(14) at that damping for the run's k: ``h = 2 zeta sqrt(k / min alpha_2)`` of the nominal
plant). The names and ranges are checked against the FMUs' model descriptions by
:func:`check_against`, before anything runs; a varied ``regulator.k`` must lie inside
criterion (13)'s range for the nominal plant unless ``allow_outside_criterion`` says so.

Designs: ``lhs`` (Latin hypercube), ``sobol``, ``random`` (``samples`` points), or
``grid``: every combination of the distributions' values, which must then all be
``choice`` or ``fixed`` (``samples`` is the number of combinations).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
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
DESIGNS = ("lhs", "sobol", "random", "grid")
#: What a ``--vary`` may name: an FMU's parameter, or the master's measurement noise.
TARGETS = ("plant", "regulator", "run")
RUN_PARAMETERS = {"noise_std": ("m", 0.0, None), "zeta": ("1", 1.0, None)}  # (unit, min, max)

#: Most samples a campaign may have (its design is made in memory at once, and 1e5
#: runs of the default 100 s take about five days on two cores, at 14 runs a minute).
SAMPLES_MAX = 100_000
SPEC_BYTES_MAX = 2**20  # a campaign file is a few hundred bytes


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
    gains : {"criterion", "paper"}
        How the LFM law's k and h are chosen (:mod:`cosim.gains`), for the nominal plant
        of each scenario's preset: the sampled values are what the regulator is not told.
    plant_preset : str or None
        The plant preset every scenario starts from (:data:`plant.presets.PRESETS`);
        None: each scenario's own.
    allow_outside_criterion : bool
        Let a varied ``regulator.k`` leave criterion (13)'s range for the nominal plant.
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
    gains: str = "criterion"
    plant_preset: str | None = None
    allow_outside_criterion: bool = False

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
        from cosim.gains import GAINS
        from plant.presets import PRESETS

        if self.gains not in GAINS:
            raise ConfigError(f"gains {self.gains!r} is invalid: valid are {', '.join(GAINS)}")
        if self.plant_preset is not None and self.plant_preset not in PRESETS:
            raise ConfigError(f"plant_preset {self.plant_preset!r} is invalid: valid are "
                              f"{', '.join(PRESETS)}")
        if not (isinstance(self.samples, int) and not isinstance(self.samples, bool)
                and 1 <= self.samples <= SAMPLES_MAX):
            raise ConfigError(f"samples = {self.samples!r} is invalid: valid are integers in "
                              f"[1, {SAMPLES_MAX}]")
        if self.design not in DESIGNS:
            raise ConfigError(f"design {self.design!r} is invalid: valid are {', '.join(DESIGNS)}")
        if self.design == "grid":
            loose = [d.text() for d in self.vary if d.kind not in ("choice", "fixed")]
            if loose:
                raise ConfigError(f"design grid takes choice and fixed distributions only, "
                                  f"not {', '.join(loose)}")
            if self.samples != self.grid_size:
                raise ConfigError(f"samples = {self.samples} is invalid with design grid: "
                                  f"valid is the number of combinations, {self.grid_size}")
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
    def grid_size(self) -> int:
        """Combinations of the distributions' values (a ``grid`` design's samples)."""
        n = 1
        for d in self.vary:
            n *= len(d.args) if d.kind == "choice" else 1
        return n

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
        if not Path(path).is_file():  # /dev/zero, a FIFO: it would be read for ever
            raise ConfigError(f"--spec {path}: not a regular file")
        with open(path, "rb") as fh:
            raw = fh.read(SPEC_BYTES_MAX + 1)
        if len(raw) > SPEC_BYTES_MAX:
            raise ConfigError(f"--spec {path}: larger than {SPEC_BYTES_MAX // 2**20} MiB, not a "
                              "campaign file")
        data = tomllib.loads(raw.decode("utf-8"))
    except OSError as exc:
        raise ConfigError(f"--spec {path}: cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"--spec {path}: not UTF-8 text ({exc.reason} at byte "
                          f"{exc.start})") from None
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


#: An open bound cannot be an FMI ``min`` or ``max`` (both inclusive): our FMUs leave it
#: out and state the interval in the variable's description ("valid (0, 2]").
_VALID = re.compile(r"valid ([\[(])(\S+), (\S+?)([\])])")


def _declared_range(v) -> tuple[tuple[float | None, float | None], tuple[bool, bool]]:
    """((lo, hi), (lo open, hi open)) of a model variable: its ``min`` and ``max``, and
    the bounds its description states where they are tighter (open ones)."""
    lo = None if v.min is None else float(v.min)
    hi = None if v.max is None else float(v.max)
    lo_open = hi_open = False
    m = _VALID.search(v.description or "")
    if m:
        try:
            d_lo, d_hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            return (lo, hi), (False, False)
        if math.isfinite(d_lo) and (lo is None or d_lo >= lo):
            lo, lo_open = d_lo, m.group(1) == "("
        if math.isfinite(d_hi) and (hi is None or d_hi <= hi):
            hi, hi_open = d_hi, m.group(4) == ")"
    return (lo, hi), (lo_open, hi_open)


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
    open_ends: dict[str, tuple[bool, bool]] = {}
    kinds: dict[str, str] = {}
    for fmu in ("plant", "regulator"):
        for name, v in variables.get(fmu, {}).items():
            key = f"{fmu}.{name}"
            ranges[key], open_ends[key] = _declared_range(v)
            kinds[key] = v.type
    for target in [d.target for d in spec.vary] + [d.target for d in spec.derive] + \
            [d.source for d in spec.derive]:
        if target not in ranges:
            fmu = target.partition(".")[0]
            valid = sorted(n.partition(".")[2] for n in ranges if n.startswith(fmu + "."))
            raise ConfigError(f"{fmu} has no parameter {target.partition('.')[2]!r}; valid "
                              f"names: {', '.join(valid)}")
    # An Integer or Boolean parameter takes whole values only: the FMU would run a
    # rounded one while the results recorded the sampled one.
    for d in spec.vary:
        kind = kinds.get(d.target, "Real")
        if kind != "Real" and not (d.kind in ("choice", "fixed")
                                   and all(float(a).is_integer() for a in d.args)):
            raise ConfigError(f"--vary {d.text()}: {d.target} is an {kind} parameter: vary it "
                              f"over whole values, e.g. {d.target}=choice:"
                              f"{','.join(str(round(a)) for a in d.args[:2])}")
    for d in spec.derive:
        if kinds.get(d.target, "Real") != "Real":
            raise ConfigError(f"--derive {d.text()}: {d.target} is an {kinds[d.target]} "
                              "parameter; only a Real one can be a factor times another")
    for d in spec.vary:
        lo, hi = ranges[d.target]
        lo_open, hi_open = open_ends.get(d.target, (False, False))
        s_lo, s_hi = d.support()
        below = lo is not None and (s_lo < lo or (lo_open and s_lo <= lo))
        above = hi is not None and (s_hi > hi or (hi_open and s_hi >= hi))
        if not (below or above):
            continue
        valid = (f"{'(' if lo_open or lo is None else '['}{'-inf' if lo is None else f'{lo:g}'}, "
                 f"{'inf' if hi is None else f'{hi:g}'}{')' if hi_open or hi is None else ']'}")
        if d.kind != "normal":
            raise ConfigError(f"--vary {d.text()}: can give values outside {d.target}'s valid "
                              f"range {valid}")
        warnings.append(f"--vary {d.text()}: the normal can sample outside {d.target}'s valid "
                        f"range {valid}; such runs are recorded as failed")
    return warnings
