"""Command line: ``python -m cosim {build,validate,bench,tune,run,compare} ...``.

Bad input gives one line on stderr and exit code 2, never a traceback; a run that fails
part-way keeps its CSV, says where and why it stopped, and exits with code 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

__all__ = ["main"]

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"


class CliError(Exception):
    """Bad input from the user: reported as one line, exit code 2."""


def _build(args: argparse.Namespace) -> int:
    from cosim.build import build_all

    for name, (path, rebuilt) in build_all(Path(args.out), force=args.force).items():
        print(f"{name}: {path} ({'built' if rebuilt else 'up to date'})")
    return 0


def _validate(args: argparse.Namespace) -> int:
    from cosim.build import FMU_NAMES, build_all
    from cosim.fmi.validate import validate_fmu_file

    if args.fmus:
        paths = [Path(p) for p in args.fmus]
    else:
        build_all(FMU_DIR)
        paths = [FMU_DIR / f"{name}.fmu" for name in FMU_NAMES]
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


def _bench(args: argparse.Namespace) -> int:
    from cosim.build import build_all
    from cosim.study.bench import DRIVERS, run_benchmark

    build_all(FMU_DIR)
    drivers = tuple(args.drivers) if args.drivers else DRIVERS
    unknown = set(drivers) - set(DRIVERS)
    if unknown:
        raise CliError(f"unknown driver(s) {sorted(unknown)}: valid are {', '.join(DRIVERS)}")
    result = run_benchmark(FMU_DIR / "Regulator.fmu", FMU_DIR / "RovPlant.fmu",
                           steps=args.steps, repeats=args.repeats, drivers=drivers,
                           report=lambda line: print(line, file=sys.stderr))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    print(f"step experiment, {result['steps']} steps of 1 ms, median of {result['repeats']}:")
    for name, us in result["us_per_step_median"].items():
        print(f"  {name:<13} {us:8.2f} us/step")
    for name, r in result["ratios"].items():
        print(f"  {name:<24} {r:6.3f}")
    if result["real_time_factor_master"]:
        print(f"  master real-time factor {result['real_time_factor_master']:.1f}, "
              f"100 s run {result['wall_100s_master_s']:.2f} s wall")
    print(f"  peak RSS {result['peak_rss_mb']:.0f} MB")
    return 0


def _tune(args: argparse.Namespace) -> int:
    from regulator.tuning import InfeasibleTuningError, tune, tune_from_map

    criteria = dict(T_r=args.Tr, c=args.c, n=args.n, T_delta=args.dt, zeta=args.zeta, k=args.k)
    try:
        if args.plant:
            from cosim.master import parse_overrides
            from plant.rov import RovModel, RovParameters

            overrides = parse_overrides(args.set)["plant"]
            try:
                params = RovParameters(**{k: float(v) for k, v in overrides.items()})
            except TypeError as exc:
                raise CliError(f"--set plant.*: {exc}") from None
            model = RovModel(params)
            result = tune_from_map(model.dydu, **criteria)
        elif args.alpha2 is not None:
            result = tune(tuple(args.alpha2), **criteria)
        else:
            raise CliError("tune needs --alpha2 MIN MAX or --plant")
    except (InfeasibleTuningError, ValueError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    source = "plant model dy''/du" if args.plant else "given range"
    print(f"alpha2 in [{result.alpha2_min:.4g}, {result.alpha2_max:.4g}] s^2/m ({source})")
    print(f"k in [{result.k_min:.4g}, {result.k_max:.4g}] 1/m  (criterion 13)")
    print(f"k = {result.k:.4g} 1/m")
    print(f"h = {result.h:.3g} 1/s  (criterion 14, zeta = {result.zeta:g})")
    print(f"sigma = {result.sigma:+g}")
    print(f"T_u in [{result.T_u_min:.4g}, {result.T_u_max:.4g}] s")
    return 0


def _writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CliError(f"output folder {out} is not writable: {exc.strerror or exc}") from None


def _built_fmus() -> None:
    from cosim.build import BuildError, build_all

    try:
        built = build_all(FMU_DIR)
    except BuildError as exc:
        raise CliError(str(exc)) from None
    for path, rebuilt in built.values():
        if rebuilt:
            print(f"built {path}")


def _run(args: argparse.Namespace) -> int:
    from cosim.fmi.instance import FmuError
    from cosim.master import OverrideError, parse_overrides, run_cosimulation
    from cosim.regulators import REGULATORS
    from cosim.results import json_safe
    from cosim.scenarios import SCENARIOS
    from cosim.study.metrics import compute_metrics

    scenarios = tuple(SCENARIOS) if args.scenario == "all" else (args.scenario,)
    out = Path(args.out)
    _writable(out)
    try:
        overrides = parse_overrides(args.set)
    except OverrideError as exc:
        raise CliError(str(exc)) from None
    choice = REGULATORS[args.controller]
    if args.regulator is None or args.plant is None:
        _built_fmus()
    reg_path = Path(args.regulator) if args.regulator else FMU_DIR / f"{choice.fmu}.fmu"
    plant_path = Path(args.plant) if args.plant else FMU_DIR / "RovPlant.fmu"

    rows, failed = [], None
    for name in scenarios:
        sc = SCENARIOS[name]
        config = sc.config(choice.parameters | overrides["regulator"], overrides["plant"],
                           duration=args.duration, dt=args.dt, coupling=args.coupling,
                           output_interval=args.output_interval)
        try:
            config.check()
            result = run_cosimulation(reg_path, plant_path, config, csv_path=out / f"{name}.csv")
        except (FmuError, OverrideError, ValueError, OSError) as exc:
            raise CliError(str(exc)) from None
        metrics = compute_metrics(result)
        report = {"scenario": name, "description": sc.description, "controller": choice.name,
                  **metrics.as_dict(), "run": result.metadata}
        (out / f"{name}.json").write_text(json.dumps(json_safe(report), indent=2,
                                                     default=str) + "\n")
        if not args.no_plot and result.n > 1:
            from cosim.study.plots import plot_run

            title = (f"{name}: {sc.description}\n{choice.label} regulator "
                     f"({config.coupling}, T_delta = {config.dt * 1e3:g} ms)")
            plot_run(result, out / f"{name}.png", title)
        rows.append((name, metrics))
        if not result.completed:
            failed = (name, result.metadata["stop_reason"], result.metadata["t_end_s"])
            break
    _print_table(rows)
    print(f"results in {out}/")
    if failed:
        print(f"error: scenario {failed[0]} stopped at t = {failed[2]:.6g} s: {failed[1]} "
              f"(the CSV keeps the samples computed so far)", file=sys.stderr)
        return 1
    return 0


def _compare(args: argparse.Namespace) -> int:
    from cosim.fmi.instance import FmuError
    from cosim.study.compare import run_comparison, update_docs

    out = Path(args.out)
    _writable(out)
    _built_fmus()
    scenarios = args.scenario or list(_scenario_names())
    regulators = args.controller or list(_controller_names())
    try:
        rows = run_comparison(FMU_DIR, out, scenarios=scenarios, regulators=regulators,
                              duration=args.duration, dt=args.dt, plots=not args.no_plot,
                              report=lambda line: print(line, file=sys.stderr))
    except (FmuError, ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    print((out / "table.md").read_text(), end="")
    if args.docs:
        note = (f"Measured by `python -m cosim compare` ({args.duration:g} s per run at "
                f"T_delta = {args.dt * 1e3:g} ms; figures in `results/compare/`).")
        update_docs(Path(args.docs), rows, note)
        print(f"table written into {args.docs}")
    print(f"results in {out}/")
    return 1 if any(r.status != "completed" for r in rows) else 0


def _scenario_names() -> tuple[str, ...]:
    return tuple(_scenarios())


def _scenarios():
    from cosim.scenarios import SCENARIOS

    return SCENARIOS


def _controller_names() -> tuple[str, ...]:
    from cosim.regulators import REGULATORS

    return tuple(REGULATORS)


def _print_table(rows) -> None:
    cols = ("overshoot_m", "settling_time_s", "rms_error_m", "max_abs_error_m",
            "saturation_fraction", "steps", "wall_time_s")
    print(f"{'scenario':<10}" + "".join(f"{c:>20}" for c in cols))
    for name, m in rows:
        d = m.as_dict()
        cells = "".join(f"{d[c]:>20d}" if isinstance(d[c], int) else f"{d[c]:>20.4g}" for c in cols)
        print(f"{name:<10}{cells}")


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


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit code 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="python -m cosim",
        description="Depth control of a tethered ROV: LFM regulator and ROV plant as FMI 2.0 "
                    "co-simulation FMUs.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("build", help="build the FMUs and the SSP file into fmus/",
                       description="Build Regulator.fmu, RovPlant.fmu, Task.fmu (those missing or "
                                   "stale against their sources) and RovDepthControl.ssp.")
    p.add_argument("--out", default=str(FMU_DIR), help="destination folder (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="rebuild even if up to date")
    p.set_defaults(func=_build)

    p = sub.add_parser("validate", help="check FMUs: FMI 2.0 schema, fmpy validation, a short run",
                       description="Check FMUs (default: the project's, built if needed) against "
                                   "the FMI 2.0 schema and fmpy's validation, and simulate each for "
                                   "50 ms with fmpy's simulate_fmu. Exit code 1 if any fails.")
    p.add_argument("fmus", nargs="*", metavar="FMU", help="FMU files to check")
    p.set_defaults(func=_validate)

    p = sub.add_parser("bench", help="speed benchmark against the FMI floor and other masters",
                       description="Time the step experiment through the plain models, raw FMI "
                                   "calls, our master, ecospy and libcosimpy, interleaved.")
    p.add_argument("--steps", type=int, default=100_000, help="steps of 1 ms (default 100000)")
    p.add_argument("--repeats", type=int, default=3, help="repetitions (median reported)")
    p.add_argument("--drivers", nargs="*", metavar="NAME", help="subset of the drivers")
    p.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    p.set_defaults(func=_bench)

    p = sub.add_parser("tune", help="criteria (13), (14): k range, k, h, sigma",
                       description="Choose the law's gains from an alpha_2 range or from the "
                                   "plant model's own d y''/d u.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--alpha2", nargs=2, type=_finite, metavar=("MIN", "MAX"),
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

    p = sub.add_parser("run", help="run the experiments through the FMUs",
                       description="Co-simulate regulator and plant FMUs with fmpy at T_delta; "
                                   "write CSV, PNG and JSON metrics per scenario. Scenarios: "
                                   + "; ".join(f"{k}: {v.description}" for k, v in
                                               _scenarios().items()))
    p.add_argument("--scenario", choices=(*_scenario_names(), "all"), default="all",
                   help="scenario to run (default: all)")
    p.add_argument("--controller", choices=_controller_names(), default="lfm",
                   help="regulator: lfm (the paper's law), lfm-exit (with exit prediction), "
                        "pid, inverse (default: %(default)s)")
    p.add_argument("--duration", type=_positive, default=100.0, help="simulated time (s)")
    p.add_argument("--dt", type=_positive, default=0.001, help="communication step (s)")
    p.add_argument("--output-interval", type=_positive, default=None, metavar="S",
                   help="keep and write one sample every S seconds, a multiple of --dt "
                        "(default: every step); long runs stay small in memory and on disk")
    p.add_argument("--set", action="append", default=[], metavar="FMU.NAME=VALUE",
                   help="parameter override, e.g. regulator.k=30 or plant.m_payload=40")
    p.add_argument("--out", default="results", help="output folder (default: %(default)s)")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    p.add_argument("--coupling", choices=("gauss-seidel", "jacobi"), default="gauss-seidel")
    p.add_argument("--regulator", metavar="PATH", help="regulator FMU (default: fmus/Regulator.fmu)")
    p.add_argument("--plant", metavar="PATH", help="plant FMU (default: fmus/RovPlant.fmu)")
    p.set_defaults(func=_run)

    p = sub.add_parser("compare", help="every regulator on every scenario: table and figures",
                       description="Run each regulator FMU on each scenario; write table.csv, "
                                   "table.md, compare.json and one figure per scenario.")
    p.add_argument("--scenario", action="append", choices=_scenario_names(),
                   help="scenario (repeatable; default: all)")
    p.add_argument("--controller", action="append", choices=_controller_names(),
                   help="regulator (repeatable; default: all)")
    p.add_argument("--duration", type=_positive, default=100.0, help="simulated time (s)")
    p.add_argument("--dt", type=_positive, default=0.001, help="communication step (s)")
    p.add_argument("--out", default="results/compare", help="output folder (default: %(default)s)")
    p.add_argument("--docs", metavar="PATH",
                   help="also write the table into the marked section of PATH "
                        "(e.g. docs/results.md)")
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    p.set_defaults(func=_compare)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
