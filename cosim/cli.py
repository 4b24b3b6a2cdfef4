"""Command line: ``python -m cosim {build,validate,bench,tune,run,compare} ...``.

Exit codes: 0 done; 1 a run or check failed part-way (its files are kept and marked) or
an I/O error; 2 bad input, found before anything is written (one line on stderr, never
a traceback); 128 + N stopped by signal N (130 Ctrl-C, 143 SIGTERM, 129 SIGHUP), with
the files of what was computed kept and marked ``"interrupted"``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from contextlib import ExitStack, contextmanager
from pathlib import Path

from paramspec import RovError

__all__ = ["main"]


def _default_fmu_dir() -> Path:
    return Path(os.environ.get("ROV_COSIM_FMUS", "fmus"))


class CliError(RovError):
    """Bad input from the user: reported as one line, exit code 2."""


class RunError(RovError):
    """A failure after work started (I/O, a failed run): one line, exit code 1."""


def _build(args: argparse.Namespace) -> int:
    from cosim.errors import BuildError
    from cosim.fmi.build import build_all

    try:
        built = build_all(Path(args.out), force=args.force)
    except (BuildError, OSError) as exc:
        raise CliError(str(exc)) from None
    for name, (path, rebuilt) in built.items():
        print(f"{name}: {path} ({'built' if rebuilt else 'up to date'})")
    return 0


def _built_fmus(fmu_dir: Path, quiet: bool = False) -> None:
    """Build the project's FMUs into ``fmu_dir`` where missing or stale, saying so."""
    from cosim.errors import BuildError
    from cosim.fmi.build import build_all

    def say(line: str) -> None:
        if not quiet:
            print(line, file=sys.stderr, flush=True)
    try:
        build_all(fmu_dir, report=say)
    except (BuildError, OSError) as exc:
        raise CliError(f"building the FMUs into {fmu_dir} failed: {exc}") from None


def _validate(args: argparse.Namespace) -> int:
    from cosim.fmi.build import FMU_NAMES
    from cosim.fmi.validate import validate_fmu_file

    if args.fmus:
        paths = [Path(p) for p in args.fmus]
        for p in paths:
            if not p.is_file():
                raise CliError(f"{p} is {'a directory' if p.is_dir() else 'missing'}, not an "
                               "FMU file")
    else:
        _built_fmus(args.fmu_dir, args.quiet)
        paths = [args.fmu_dir / f"{name}.fmu" for name in FMU_NAMES]
    failed = 0
    for path in paths:
        report = validate_fmu_file(path)
        failed += not report.passed
        print(f"{'PASS' if report.passed else 'FAIL'}  {path}")
        for check, problems in report.problems.items():
            print(f"      {check}: {'ok' if not problems else f'{len(problems)} problem(s)'}")
            for p in problems:
                print(f"        - {p}")
    return 1 if failed else 0


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _json_target(path: str | None) -> Path | None:
    """``--json PATH`` checked up front: a file in an existing folder."""
    if path is None:
        return None
    target = Path(path)
    if target.is_dir():
        raise CliError(f"--json {path}: is a directory; give a file name")
    if not target.parent.is_dir():
        raise CliError(f"--json {path}: folder {target.parent} does not exist")
    return target


def _bench(args: argparse.Namespace) -> int:
    from cosim.study.bench import DRIVERS, DriverError, run_benchmark

    drivers = tuple(args.drivers) if args.drivers else DRIVERS
    unknown = set(drivers) - set(DRIVERS)
    if unknown:
        raise CliError(f"unknown driver(s) {sorted(unknown)}: valid are {', '.join(DRIVERS)}")
    target = _json_target(args.json)
    _built_fmus(args.fmu_dir, args.quiet)
    try:
        result = run_benchmark(args.fmu_dir / "Regulator.fmu", args.fmu_dir / "RovPlant.fmu",
                               steps=args.steps, repeats=args.repeats, drivers=drivers,
                               report=None if args.quiet else _say)
    except DriverError as exc:
        raise CliError(str(exc)) from None
    print(f"step experiment, {result['steps']} steps of 1 ms, median of {result['repeats']}:")
    for name, us in result["us_per_step_median"].items():
        print(f"  {name:<13} {us:8.2f} us/step")
    for name, r in result["ratios"].items():
        print(f"  {name:<24} {r:6.3f}")
    if result["real_time_factor_master"]:
        print(f"  master real-time factor {result['real_time_factor_master']:.1f}, "
              f"100 s run {result['wall_100s_master_s']:.2f} s wall")
    print(f"  peak RSS {result['peak_rss_mb']:.0f} MB")
    print("each FMI call of the hot loop alone, from Python (raw ctypes, the loop's own "
          "arguments; the master's C loop does not pay the ctypes part):")
    for name, us in result["us_per_call_median"].items():
        print(f"  {name:<29} {us:6.2f} us/call")
    print("a run's fixed cost in a fresh process (check, C loop, extract, instantiate, "
          "initialize):")
    for kind, phases in result["startup_s"].items():
        print(f"  {kind:<13} {phases['fixed']:6.3f} s (plant {phases['plant']:.3f} s, C loop "
              f"{phases['loop']:.3f} s; imports before it {phases['imports']:.3f} s)")
    if target is not None:
        try:
            target.write_text(json.dumps(result, indent=2) + "\n")
        except OSError as exc:
            raise RunError(f"writing {target} failed: {exc.strerror or exc} (the results "
                            "are printed above)") from None
    return 0


def _tune(args: argparse.Namespace) -> int:
    from regulator.tuning import tune, tune_from_map

    criteria = dict(T_r=args.Tr, c=args.c, n=args.n, T_delta=args.dt, zeta=args.zeta, k=args.k)
    if args.set and not args.plant:
        raise CliError("--set is used only with --plant (plant.NAME=VALUE)")
    try:
        if args.plant:
            from cosim.config import parse_overrides
            from cosim.errors import OverrideError
            from plant.rov import RovModel, RovParameters

            try:
                overrides = parse_overrides(args.set, fmus=("plant",))["plant"]
            except OverrideError as exc:
                raise CliError(str(exc)) from None
            valid = RovParameters.__dataclass_fields__
            for name in overrides:
                if name not in valid:
                    raise CliError(f"plant has no parameter {name!r}; valid names: "
                                   f"{', '.join(sorted(valid))}")
            from cosim.regulators import plain_parameters

            try:
                params = plain_parameters(RovParameters, overrides)
            except ValueError:
                raise CliError(f"--set plant.*: not a number in {overrides}") from None
            model = RovModel(params)
            # The propeller overrun by the flow (its thrust against the command: low
            # command, fast motion along it) is outside the law's domain, like the dead
            # zone: d y''/d u there vanishes or turns.
            result = tune_from_map(model.dydu, where=model.thrust_follows, **criteria)
        elif args.alpha2 is not None:
            result = tune(tuple(args.alpha2), **criteria)
        else:
            raise CliError("tune needs --alpha2 MIN MAX or --plant")
    except RovError as exc:  # infeasible criteria, a parameter out of range, the tether
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    source = "plant model dy''/du" if args.plant else "given range"
    print(f"alpha2 in [{result.alpha2_min:.4g}, {result.alpha2_max:.4g}] s^2/m ({source})")
    if result.excluded:
        print(f"  ({100 * result.excluded:.1f} % of the (u, v) grid left out: the thrust "
              "opposes the command there, the propeller overrun by the flow)")
    print(f"k in [{result.k_min:.4g}, {result.k_max:.4g}] 1/m  (criterion 13)")
    print(f"k = {result.k:.4g} 1/m")
    print(f"h = {result.h:.3g} 1/s  (criterion 14, zeta = {result.zeta:g})")
    print(f"sigma = {result.sigma:+g}")
    print(f"T_u in [{result.T_u_min:.4g}, {result.T_u_max:.4g}] s")
    return 0


def _regulator_choice(args: argparse.Namespace):
    """(name, FMU path, parameters) of the regulator that will run.

    ``--regulator`` alone runs that FMU under its own model name; with ``--controller``
    the FMU must be the one that controller names, so the record says what ran.
    """
    from cosim.errors import FmuError
    from cosim.fmi.instance import describe
    from cosim.regulators import REGULATORS

    if args.regulator is None:
        choice = REGULATORS[args.controller or "lfm"]
        return choice.name, args.fmu_dir / f"{choice.fmu}.fmu", choice.parameters
    path = Path(args.regulator)
    try:
        ident = describe(path).coSimulation.modelIdentifier
    except FmuError as exc:
        raise CliError(str(exc)) from None
    if args.controller is None:
        return ident, path, {}
    choice = REGULATORS[args.controller]
    if ident != choice.fmu:
        raise CliError(f"--controller {choice.name} runs {choice.fmu} FMUs, but --regulator "
                       f"{path} is a {ident} FMU; leave out --controller to run it under its "
                       "own name")
    return choice.name, path, choice.parameters


@contextmanager
def _held(path: Path):
    """The output folder ``path``, held for this run; a folder that cannot be held (busy,
    not writable) is a :class:`CliError`, raised before anything is written."""
    from cosim.outputs import FolderBusyError, OutputFolder

    with ExitStack() as stack:
        try:
            folder = stack.enter_context(OutputFolder(path))
        except FolderBusyError as exc:
            raise CliError(str(exc)) from None
        except OSError as exc:
            raise CliError(f"output folder {path} is not writable: {exc.strerror or exc}") from None
        yield folder


def _run(args: argparse.Namespace) -> int:
    from cosim import stopping
    from cosim.config import parse_overrides
    from cosim.errors import ConfigError, FmuError
    from cosim.master import check_run
    from cosim.study.scenarios import SCENARIOS

    scenarios = tuple(SCENARIOS) if args.scenario == "all" else (args.scenario,)
    try:
        overrides = parse_overrides(args.set)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    if args.regulator is None or args.plant is None:
        _built_fmus(args.fmu_dir, args.quiet)
    name, reg_path, reg_params = _regulator_choice(args)
    plant_path = Path(args.plant) if args.plant else args.fmu_dir / "RovPlant.fmu"
    configs = {}
    for sc_name in scenarios:
        configs[sc_name] = SCENARIOS[sc_name].config(
            reg_params | overrides["regulator"], overrides["plant"], duration=args.duration,
            dt=args.dt, coupling=args.coupling, output_interval=args.output_interval)
        try:
            check_run(reg_path, plant_path, configs[sc_name])
        except (ConfigError, FmuError) as exc:
            raise CliError(str(exc)) from None
    out = Path(args.out) / name
    rows, code = [], 0
    try:
        with _held(out) as folder:
            _run_scenarios(args, folder, name, reg_path, plant_path, scenarios, configs, rows)
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    _print_table(rows)
    print(f"results in {out}/")
    failed = next(((r[0], r[2]) for r in rows if r[2].status != "completed"), None)
    if failed:
        sc_name, info = failed
        print(f"error: scenario {sc_name} stopped at t = {info.t_end_s:.6g} s: "
              f"{info.stop_reason} (the files keep what was computed, status "
              f"{str(info.status)!r})", file=sys.stderr)
        code = 1
    signum = stopping.received()
    if signum is not None:
        return 128 + signum
    return code


def _run_scenarios(args, folder, name, reg_path, plant_path, scenarios, configs, rows) -> None:
    """Run each scenario into ``folder``; stop after the first that does not complete."""
    from cosim import stopping
    from cosim.errors import ConfigError, FmuError
    from cosim.master import run_cosimulation
    from cosim.progress import Tracker
    from cosim.results import json_safe
    from cosim.study.scenarios import SCENARIOS

    tracker = Tracker(len(scenarios), sum(configs[s].steps for s in scenarios), quiet=args.quiet)
    for sc_name in scenarios:
        sc, config = SCENARIOS[sc_name], configs[sc_name]
        if stopping.received() is not None:
            return
        progress = tracker.item(sc_name, config.steps, config.dt)
        tracker.say(f"{progress.label}: {config.duration:g} s at dt = {config.dt:g} s "
                    f"({config.steps} steps), {name} regulator")
        try:
            result = run_cosimulation(reg_path, plant_path, config,
                                      csv_path=folder.stage(f"{sc_name}.csv"),
                                      progress=progress, keep_rows=0 if args.no_plot else 20_000)
        except (ConfigError, FmuError) as exc:
            raise CliError(str(exc)) from None
        report = {"scenario": sc_name, "description": sc.description, "controller": name,
                  **result.metrics.as_dict(), "run": result.info.as_dict()}
        folder.stage(f"{sc_name}.json").write_text(
            json.dumps(json_safe(report), indent=2, default=str) + "\n")
        if not args.no_plot and result.n > 1:
            from cosim.study.plots import plot_run

            title = (f"{sc_name}: {sc.description}\n{name} regulator "
                     f"({config.coupling}, T_delta = {config.dt * 1e3:g} ms)")
            plot_run(result, folder.stage(f"{sc_name}.png"), title)
        folder.commit(sc_name)
        rows.append((sc_name, result.metrics, result.info))
        if not result.completed:
            return


def _compare(args: argparse.Namespace) -> int:
    from cosim import stopping
    from cosim.errors import ConfigError, FmuError
    from cosim.progress import Tracker
    from cosim.study.compare import check_comparison, run_comparison, update_docs

    if args.docs is not None:
        docs = Path(args.docs)
        if docs.is_dir() or not docs.parent.is_dir():
            raise CliError(f"--docs {args.docs}: not a file in an existing folder")
    out = Path(args.out)
    _built_fmus(args.fmu_dir, args.quiet)
    scenarios = args.scenario or list(_scenario_names())
    regulators = args.controller or list(_controller_names())
    try:
        check_comparison(args.fmu_dir, scenarios=scenarios, regulators=regulators,
                         duration=args.duration, dt=args.dt)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    n_runs = len(scenarios) * len(regulators)
    tracker = Tracker(n_runs, n_runs * round(args.duration / args.dt), quiet=args.quiet,
                      closing_lines=False)
    try:
        with _held(out) as folder:
            rows = run_comparison(args.fmu_dir, folder, scenarios=scenarios,
                                  regulators=regulators, duration=args.duration, dt=args.dt,
                                  plots=not args.no_plot, tracker=tracker)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    print((out / "table.md").read_text(), end="")
    if args.docs:
        note = (f"Measured by `python -m cosim compare` ({args.duration:g} s per run at "
                f"T_delta = {args.dt * 1e3:g} ms; figures in `results/compare/`).")
        try:
            update_docs(Path(args.docs), rows, note)
        except OSError as exc:
            raise RunError(f"writing {args.docs} failed: {exc.strerror or exc}") from None
        print(f"table written into {args.docs}")
    print(f"results in {out}/")
    if stopping.received() is not None:
        return 128 + stopping.received()
    return 1 if any(r.status != "completed" for r in rows) else 0


def _campaign_spec(args: argparse.Namespace):
    """The campaign of ``--spec`` with the options on top: they add to the file, and win
    for a parameter both name."""
    from cosim.campaign.spec import CampaignSpec, load_spec, parse_derive, parse_vary

    kwargs = load_spec(Path(args.spec)) if args.spec else {}
    for key, items, parse in (("vary", args.vary, parse_vary),
                              ("derive", args.derive, parse_derive)):
        given = {d.target: d for d in kwargs.get(key, ())}
        given |= {d.target: d for d in map(parse, items)}
        kwargs[key] = tuple(given.values())
    for key, value in (("scenarios", args.scenario), ("controllers", args.controller),
                       ("samples", args.samples), ("design", args.design),
                       ("seed", args.seed), ("duration", args.duration), ("dt", args.dt),
                       ("spec_overshoot", args.spec_overshoot),
                       ("spec_settling", args.spec_settling)):
        if value is not None:
            kwargs[key] = tuple(value) if isinstance(value, list) else value
    return CampaignSpec(**kwargs)


def _campaign(args: argparse.Namespace) -> int:
    from cosim import stopping
    from cosim.campaign.run import prepare, report_only, run_campaign
    from cosim.errors import ConfigError, FmuError
    from cosim.outputs import FolderBusyError
    from cosim.progress import Counter

    try:
        spec = _campaign_spec(args)
        _built_fmus(args.fmu_dir, args.quiet)
        prepared = prepare(spec, args.fmu_dir)
    except (ConfigError, FmuError) as exc:
        raise CliError(str(exc)) from None
    except TypeError as exc:  # a TOML value of the wrong kind
        raise CliError(f"--spec {args.spec}: {exc}") from None
    for warning in prepared.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    out = Path(args.out) if args.out else Path("results") / "campaigns" / prepared.campaign_id
    try:
        if args.report:
            summary = report_only(prepared, out)
            outcome = None
        else:
            counter = Counter("campaign", 0, quiet=args.quiet)

            def start(todo: int, skipped: int) -> None:
                counter.say(f"campaign {prepared.campaign_id}: {todo + skipped} runs, "
                            f"{skipped} already in {out}, {todo} to run")
                counter.begin(todo)
            outcome = run_campaign(prepared, out, workers=args.workers,
                                   scheduler=args.scheduler, on_start=start,
                                   on_row=lambda row: counter(row["status"] != "completed"))
            counter.finish()
            summary = outcome.summary
    except (ConfigError, FolderBusyError) as exc:  # the folder, the results file, the scheduler
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    _print_campaign(summary)
    if outcome is not None and outcome.ran:
        ex = outcome.execution
        print(f"ran {outcome.ran} runs ({outcome.failed} failed) on {ex.get('workers')} workers "
              f"in {ex.get('wall_s', 0.0):.1f} s")
    print(f"results in {out}/ (results.sqlite, runs.csv, report.md)")
    signum = stopping.received()
    return 128 + signum if signum is not None else 0


def _print_campaign(summary: dict) -> None:
    print(f"{'scenario':<12}{'controller':<10}{'runs':>6}{'failed':>7}{'P(spec)':>9}"
          f"{'P(5 cm)':>9}{'overshoot p50':>15}{'settling p50':>14}")
    for scenario, by_ctrl in summary["groups"].items():
        for ctrl, g in by_ctrl.items():
            o = (g["percentiles"]["overshoot_m"] or {}).get("p50")
            s = (g["percentiles"]["settling_time_s"] or {}).get("p50")
            print(f"{scenario:<12}{ctrl:<10}{g['runs']:>6}{g['failed']:>7}{g['p_spec']:>9.2f}"
                  f"{g['p_end_error_within_5cm']:>9.2f}"
                  f"{'n/a' if o is None else f'{o:.3f} m':>15}"
                  f"{'n/a' if s is None else ('never' if s == float('inf') else f'{s:.1f} s'):>14}")


def _scenario_names() -> tuple[str, ...]:
    return tuple(_scenarios())


def _scenarios():
    from cosim.study.scenarios import SCENARIOS

    return SCENARIOS


def _controller_names() -> tuple[str, ...]:
    from cosim.regulators import REGULATORS

    return tuple(REGULATORS)


def _controller_labels() -> dict[str, str]:
    from cosim.regulators import REGULATORS

    return {name: c.label for name, c in REGULATORS.items()}


def _print_table(rows) -> None:
    cols = ("overshoot_m", "settling_time_s", "rms_error_m", "max_abs_error_m",
            "saturation_fraction", "steps", "wall_time_s")

    def cell(c, v):
        if v is None:
            return f"{'never' if c == 'settling_time_s' else 'n/a':>20}"
        return f"{v:>20d}" if isinstance(v, int) else f"{v:>20.4g}"

    print(f"{'scenario':<10}" + "".join(f"{c:>20}" for c in cols))
    for name, m, *_ in rows:
        d = m.as_dict()
        print(f"{name:<10}" + "".join(cell(c, d[c]) for c in cols))


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _positive(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _whole(minimum: int):
    """An argparse type: a whole number of at least ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be >= {minimum}")
        return value
    return parse


_count = _whole(1)  # steps, repeats, samples, workers
_seed = _whole(0)


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit code 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default, unless its help already says it or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def _quiet_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", "-q", action="store_true",
                   help="no progress on stderr (errors are still reported)")


def _fmu_dir_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fmu-dir", type=Path, default=_default_fmu_dir(),
                   help="folder of the project's FMUs, built there when missing or stale "
                        "(default: $ROV_COSIM_FMUS or ./fmus; now %(default)s)")


def _versions() -> str:
    from importlib.metadata import PackageNotFoundError, version

    def of(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"
    return (f"rov-lfm-cosim {of('rov-lfm-cosim')} (fmpy {of('fmpy')}, PythonFMU "
            f"{of('pythonfmu')}, Python {sys.version.split()[0]})")


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m cosim``."""
    fmt = _Formatter
    parser = _Parser(
        prog="python -m cosim",
        description="Depth control of a tethered ROV: LFM regulator and ROV plant as FMI 2.0 "
                    "co-simulation FMUs. Exit codes: 0 done, 1 a run failed part-way or an I/O "
                    "error, 2 bad input, 128+N stopped by signal N.",
    )
    parser.add_argument("--version", action="version", version=_versions(),
                        help="print the versions of this package, fmpy, PythonFMU and Python")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("build", help="build the FMUs and the SSP file into fmus/",
                       formatter_class=fmt,
                       description="Build Regulator.fmu, RovPlant.fmu, Task.fmu (those missing or "
                                   "stale against their sources) and RovDepthControl.ssp.")
    p.add_argument("--out", default=str(_default_fmu_dir()), help="destination folder")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=_build)

    p = sub.add_parser("validate", help="check FMUs: FMI 2.0 schema, fmpy validation, a short run",
                       formatter_class=fmt,
                       description="Check FMUs (default: the project's, built if needed) against "
                                   "the FMI 2.0 schema and fmpy's validation, and simulate each for "
                                   "50 ms with fmpy's simulate_fmu. Exit code 1 if any fails.")
    p.add_argument("fmus", nargs="*", metavar="FMU", help="FMU files to check")
    _fmu_dir_option(p)
    _quiet_option(p)
    p.set_defaults(func=_validate)

    p = sub.add_parser("bench", help="speed benchmark against the FMI floor and other masters",
                       formatter_class=fmt,
                       description="Time the step experiment through the plain models, raw FMI "
                                   "calls, our master (in this process, and as a whole `python "
                                   "-m cosim run`), ecospy and libcosimpy (the SSP run to the "
                                   "end in one call, and fed from Python each step), "
                                   "interleaved.")
    p.add_argument("--steps", type=_count, default=100_000, help="steps of 1 ms")
    p.add_argument("--repeats", type=_count, default=3, help="repetitions (median reported)")
    p.add_argument("--drivers", nargs="*", metavar="NAME", help="subset of the drivers")
    p.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    _fmu_dir_option(p)
    _quiet_option(p)
    p.set_defaults(func=_bench)

    p = sub.add_parser("tune", help="criteria (13), (14): k range, k, h, sigma",
                       formatter_class=fmt,
                       description="Choose the law's gains from an alpha_2 range or from the "
                                   "plant model's own d y''/d u.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--alpha2", nargs=2, type=_positive, metavar=("MIN", "MAX"),
                     help="range of alpha_2 = (d y''/d u)^-1 over the domain (s^2/m)")
    src.add_argument("--plant", action="store_true",
                     help="sample the plant model's d y''/d u over u in [-1,-0.1] U [0.1,1], "
                          "y' in [-1,1] m/s")
    p.add_argument("--set", action="append", default=[], metavar="plant.NAME=VALUE",
                   help="plant parameter override for --plant (repeatable)")
    p.add_argument("--Tr", type=_positive, default=2.0, help="reference time constant T_r (s)")
    p.add_argument("--c", type=_positive, default=10.0, help="ratio T_r/T_u >= c")
    p.add_argument("--n", type=_positive, default=10.0, help="ratio T_u/T_delta >= n")
    p.add_argument("--dt", type=_positive, default=0.001, help="control period T_delta (s)")
    p.add_argument("--zeta", type=_positive, default=1.0, help="damping of the u contour")
    p.add_argument("--k", type=_positive, default=None,
                   help="gain to use (1/m); default k_min rounded up to 3 significant figures")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_tune)

    p = sub.add_parser("run", help="run the experiments through the FMUs", formatter_class=fmt,
                       description="Co-simulate regulator and plant FMUs with fmpy at T_delta; "
                                   "write CSV, PNG and JSON metrics per scenario into "
                                   "OUT/CONTROLLER/. Scenarios: "
                                   + "; ".join(f"{k}: {v.description}" for k, v in
                                               _scenarios().items()))
    p.add_argument("--scenario", choices=(*_scenario_names(), "all"), default="all",
                   help="scenario to run")
    p.add_argument("--controller", choices=_controller_names(), default=None,
                   help="regulator: " + "; ".join(f"{n}: {label}" for n, label in
                                                  _controller_labels().items())
                        + " (default: lfm, or the --regulator FMU's own name)")
    p.add_argument("--duration", type=_positive, default=100.0,
                   help="simulated time (s), a multiple of --dt")
    p.add_argument("--dt", type=_positive, default=0.001,
                   help="communication step (s), a multiple of the regulator's T_delta")
    p.add_argument("--output-interval", type=_positive, default=None, metavar="S",
                   help="keep and write one sample every S seconds, a multiple of --dt and at "
                        "most --duration (default: every step); metrics still use every step")
    p.add_argument("--set", action="append", default=[], metavar="FMU.NAME=VALUE",
                   help="parameter override, e.g. regulator.k=30 or plant.m_payload=40")
    p.add_argument("--out", default="results", help="output folder")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    p.add_argument("--coupling", choices=_couplings(), default="gauss-seidel",
                   help="data exchange order")
    p.add_argument("--regulator", metavar="PATH",
                   help="regulator FMU (default: the --controller's FMU in --fmu-dir)")
    p.add_argument("--plant", metavar="PATH", help="plant FMU (default: RovPlant.fmu in --fmu-dir)")
    _fmu_dir_option(p)
    _quiet_option(p)
    p.set_defaults(func=_run)

    p = sub.add_parser("campaign", help="Monte Carlo over the uncertain parameters, on Dask",
                       formatter_class=fmt,
                       description="Run scenarios x regulators x samples of the uncertain "
                                   "parameters (--vary FMU.NAME=DIST, or a TOML --spec) as full "
                                   "FMU co-simulations on a local Dask cluster or a running one; "
                                   "results in OUT/results.sqlite (one row per run, written as "
                                   "runs finish; a second invocation resumes), runs.csv and a "
                                   "report. DIST: uniform:LO:HI, normal:MEAN:SD, choice:A,B,..., "
                                   "fixed:V; FMU: plant, regulator, or run (noise_std).")
    p.add_argument("--spec", metavar="FILE", help="campaign file (TOML, table [campaign]; "
                   "e.g. campaigns/uncertainty.toml); the options below add to it")
    p.add_argument("--scenario", action="append", choices=_scenario_names(),
                   help="scenario (repeatable; default: step)")
    p.add_argument("--controller", action="append", choices=_controller_names(),
                   help="regulator (repeatable; default: lfm, lfm-exit, pid)")
    p.add_argument("--vary", action="append", default=[], metavar="FMU.NAME=DIST",
                   help="an uncertain parameter, e.g. plant.m_payload=uniform:0:60")
    p.add_argument("--derive", action="append", default=[], metavar="FMU.NAME=F*FMU.OTHER",
                   help="a parameter set from a varied one, e.g. "
                        "plant.W_payload=3.107*plant.m_payload")
    p.add_argument("--samples", type=_count, help="samples of the uncertain parameters "
                   "(default: 10)")
    p.add_argument("--design", choices=("lhs", "sobol", "random"),
                   help="sampling design (default: lhs, Latin hypercube)")
    p.add_argument("--seed", type=_seed, help="seed of the design (default: 0)")
    p.add_argument("--duration", type=_positive, help="simulated time per run (s; default: 100)")
    p.add_argument("--dt", type=_positive, help="communication step (s; default: 0.001)")
    p.add_argument("--spec-overshoot", type=_positive, metavar="M",
                   help="overshoot a run must not exceed to meet the spec (m; default: 0.05)")
    p.add_argument("--spec-settling", type=_positive, metavar="S",
                   help="settling time a run must not exceed to meet the spec (s; default: 20)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_count, help="worker processes of the local cluster "
                       "(default: one per core)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a "
                            "local cluster)")
    p.add_argument("--out", help="output folder (default: results/campaigns/CAMPAIGN_ID)")
    p.add_argument("--report", action="store_true",
                   help="only write the report from the results file in --out; run nothing")
    _fmu_dir_option(p)
    _quiet_option(p)
    p.set_defaults(func=_campaign)

    p = sub.add_parser("compare", help="every regulator on every scenario: table and figures",
                       formatter_class=fmt,
                       description="Run each regulator FMU on each scenario; write table.csv, "
                                   "table.md, compare.json and one figure per scenario.")
    p.add_argument("--scenario", action="append", choices=_scenario_names(),
                   help="scenario (repeatable; default: all)")
    p.add_argument("--controller", action="append", choices=_controller_names(),
                   help="regulator (repeatable; default: all)")
    p.add_argument("--duration", type=_positive, default=100.0, help="simulated time (s)")
    p.add_argument("--dt", type=_positive, default=0.001, help="communication step (s)")
    p.add_argument("--out", default="results/compare", help="output folder")
    p.add_argument("--docs", metavar="PATH",
                   help="also write the table into the marked section of PATH "
                        "(e.g. docs/results.md)")
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    _fmu_dir_option(p)
    _quiet_option(p)
    p.set_defaults(func=_compare)
    return parser


def _couplings() -> tuple[str, ...]:
    from cosim.config import COUPLINGS

    return COUPLINGS


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m cosim``; returns the exit code."""
    from cosim import stopping

    parser = make_parser()
    args = parser.parse_args(argv)
    stopping.install()
    try:
        return args.func(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except RovError as exc:  # one a command did not translate: bad input (2) or not (1)
        print(f"error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, ValueError) else 1
    except stopping.Interrupted as exc:
        print(f"error: {exc}; nothing more was run", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("error: interrupted by SIGINT; nothing more was run", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away: say so once, on the stream that remains.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        print("error: standard output was closed (broken pipe)", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {exc.strerror or exc}"
              + (f": {exc.filename}" if getattr(exc, "filename", None) else ""), file=sys.stderr)
        return 1
