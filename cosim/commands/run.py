"""``python -m cosim run``: the scenarios through the FMUs, into OUT/CONTROLLER/."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from cosim.commands.common import (
    CliError,
    Formatter,
    RunError,
    built_fmus,
    check_dt,
    controller_labels,
    controller_names,
    couplings,
    fmu_dir_option,
    gains_option,
    held,
    out_option,
    positive,
    preset_option,
    quiet_option,
    scenario_names,
    scenarios,
    set_option,
)
from paramspec import RovError

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``run`` to the subcommands ``sub``."""
    p = sub.add_parser("run", help="run the experiments through the FMUs", formatter_class=Formatter,
                       description="Co-simulate regulator and plant FMUs with fmpy at T_delta; "
                                   "write CSV, PNG and JSON metrics per scenario into "
                                   "OUT/CONTROLLER/. Scenarios: "
                                   + "; ".join(f"{k}: {v.description}" for k, v in
                                               scenarios().items()))
    p.add_argument("--scenario", choices=(*scenario_names(), "all"), default="all",
                   help="scenario to run")
    p.add_argument("--controller", choices=controller_names(), default=None,
                   help="regulator: " + "; ".join(f"{n}: {label}" for n, label in
                                                  controller_labels().items())
                        + " (default: lfm, or the --regulator FMU's own name)")
    p.add_argument("--duration", type=positive, default=100.0,
                   help="simulated time (s), a multiple of --dt")
    p.add_argument("--dt", type=positive, default=0.001,
                   help="communication step (s), a multiple of the regulator's T_delta")
    p.add_argument("--output-interval", type=positive, default=None, metavar="S",
                   help="keep and write one sample every S seconds, a multiple of --dt and at "
                        "most --duration (default: 0.01 s where it is one, else every step); "
                        "the metrics use every step whatever it is")
    gains_option(p)
    preset_option(p)
    set_option(p, "FMU.NAME=VALUE",
               "parameter override, e.g. regulator.k=30 or plant.m_payload=40")
    out_option(p, "results", "output folder")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG figures")
    p.add_argument("--coupling", choices=couplings(), default="gauss-seidel",
                   help="data exchange order")
    p.add_argument("--regulator", metavar="PATH",
                   help="regulator FMU (default: the --controller's FMU in --fmu-dir)")
    p.add_argument("--plant", metavar="PATH", help="plant FMU (default: RovPlant.fmu in --fmu-dir)")
    fmu_dir_option(p)
    quiet_option(p)
    p.set_defaults(func=main)


def regulator_choice(args: argparse.Namespace):
    """(name, FMU path) of the regulator that will run.

    ``--regulator`` alone runs that FMU under its own model name; with ``--controller``
    the FMU must be the one that controller names, so the record says what ran.
    """
    from cosim.errors import FmuError
    from cosim.fmi.instance import describe
    from cosim.regulators import REGULATORS

    if args.regulator is None:
        choice = REGULATORS[args.controller or "lfm"]
        return choice.name, args.fmu_dir / f"{choice.fmu}.fmu"
    path = Path(args.regulator)
    try:
        ident = describe(path).coSimulation.modelIdentifier
    except FmuError as exc:
        raise CliError(str(exc)) from None
    if args.controller is None:
        return ident, path
    choice = REGULATORS[args.controller]
    if ident != choice.fmu:
        raise CliError(f"--controller {choice.name} runs {choice.fmu} FMUs, but --regulator "
                       f"{path} is a {ident} FMU; leave out --controller to run it under its "
                       "own name")
    return choice.name, path


def main(args: argparse.Namespace) -> int:
    """Check every scenario's run, then run them into one held folder; print the table."""
    from cosim import stopping
    from cosim.config import parse_overrides
    from cosim.errors import ConfigError, FmuError
    from cosim.master import check_run
    from cosim.regulators import REGULATORS
    from cosim.study.scenarios import SCENARIOS

    names = tuple(SCENARIOS) if args.scenario == "all" else (args.scenario,)
    if args.output_interval is None:
        args.output_interval = default_output_interval(args.duration, args.dt)
    try:
        overrides = parse_overrides(args.set)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    if args.regulator is None or args.plant is None:
        built_fmus(args.fmu_dir, args.quiet)
    name, reg_path = regulator_choice(args)
    plant_path = Path(args.plant) if args.plant else args.fmu_dir / "RovPlant.fmu"
    check_dt(args.dt, reg_path, overrides["regulator"])
    runs = {}
    for sc_name in names:
        try:
            # The run's own checks first (the paper's gains need no computing), so that a
            # bad value is named as such before the criterion meets it.
            for gains in dict.fromkeys(("paper", args.gains)):
                runs[sc_name] = SCENARIOS[sc_name].run(
                    name if name in REGULATORS else None, gains=gains,
                    preset=args.plant_preset, regulator_overrides=overrides["regulator"],
                    plant_overrides=overrides["plant"], duration=args.duration, dt=args.dt,
                    coupling=args.coupling, output_interval=args.output_interval)
                check_run(reg_path, plant_path, runs[sc_name].config)
        except (RovError, FmuError) as exc:  # a preset, the criterion, the run's check
            raise CliError(str(exc)) from None
    out = Path(args.out) / name
    rows = []
    try:
        with held(out) as folder:
            _run_scenarios(args, folder, name, reg_path, plant_path, runs, rows)
    except OSError as exc:
        raise RunError(f"writing into {out} failed: {exc.strerror or exc}") from None
    _print_table(rows, [n for n in names if n not in {r[0] for r in rows}])
    every = (f"a row every {args.output_interval * 1e3:g} ms" if args.output_interval
             else "every step")
    print(f"results in {out}/ (CSV: {every}; metrics from every step)")
    failed = next(((r[0], r[2]) for r in rows if r[2].status != "completed"), None)
    if failed:
        sc_name, info = failed
        print(f"error: scenario {sc_name} stopped at t = {info.t_end_s:.6g} s: "
              f"{info.stop_reason} (the files keep what was computed, status "
              f"{str(info.status)!r})", file=sys.stderr)
        signum = stopping.received()
        # Its line names the signal: the CLI adds none.
        return 128 + signum if info.status == "interrupted" and signum is not None else 1
    return 0


def _run_scenarios(args, folder, name, reg_path, plant_path, runs, rows) -> None:
    """Run each scenario into ``folder``; stop after the first that does not complete.

    Each scenario's files are committed whole: its CSV and JSON first, then its figure;
    a stop signal that arrives after its simulation is done only keeps the next one
    from starting (a second one drops the figure). ``index.json`` says which run of
    this command wrote each scenario's files (a folder may keep those of earlier runs).
    """
    from cosim import stopping
    from cosim.errors import ConfigError, FmuError
    from cosim.master import run_cosimulation
    from cosim.progress import Tracker
    from cosim.results import json_safe

    tracker = Tracker([(r.config.steps, r.kind) for r in runs.values()], quiet=args.quiet)
    batch = {"id": f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}",
             "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "command": sys.argv[1:],
             "scenarios": list(runs)}
    for sc_name, planned in runs.items():
        sc, config = planned.scenario, planned.config
        if stopping.received() is not None:
            return
        progress = tracker.item(sc_name, config.steps, config.dt)
        tracker.say(f"{progress.label}: {config.duration:g} s at dt = {config.dt:g} s "
                    f"({config.steps} steps), {name} regulator")
        with stopping.deferred():  # what is computed is written whole (its start aside)
            try:
                result = run_cosimulation(reg_path, plant_path, config,
                                          csv_path=folder.stage(f"{sc_name}.csv"),
                                          progress=progress,
                                          keep_rows=0 if args.no_plot else 20_000)
            except (ConfigError, FmuError) as exc:
                raise CliError(str(exc)) from None
            report = {"scenario": sc_name, "status": str(result.info.status),
                      "description": sc.description, "controller": name,
                      **planned.record(), **result.metrics.as_dict(),
                      "run": result.info.as_dict(), "batch": batch["id"]}
            folder.stage(f"{sc_name}.json").write_text(
                json.dumps(json_safe(report), indent=2, default=str) + "\n")
            folder.commit(sc_name)
            _index(folder, batch, sc_name, str(result.info.status))
            rows.append((sc_name, result.metrics, result.info))
            if (not args.no_plot and result.n > 1 and result.completed
                    and stopping.received() is None):
                from cosim.study.plots import events_of, plot_run

                title = (f"{sc_name}: {sc.description}\n{name} regulator "
                         f"({config.coupling}, T_delta = {config.dt * 1e3:g} ms)")
                plot_run(result, folder.stage(f"{sc_name}.png"), title,
                         events_of(config.plant_parameters, config.duration))
                folder.commit(sc_name)
        if not result.completed:
            return


def _index(folder, batch: dict, scenario: str, status: str) -> None:
    """Record in ``index.json`` that ``batch`` wrote ``scenario``'s files (an index this
    process did not write is read as data: anything unexpected in it is dropped)."""
    path = folder.path / "index.json"
    index: dict = {"batches": {}, "files": {}}
    try:
        old = json.loads(path.read_text())
        if isinstance(old, dict):
            index["batches"] = {k: v for k, v in old.get("batches", {}).items()
                                if isinstance(k, str) and isinstance(v, dict)}
            index["files"] = {k: v for k, v in old.get("files", {}).items()
                              if isinstance(k, str) and isinstance(v, dict)}
    except (OSError, ValueError, AttributeError):
        pass
    index["batches"][batch["id"]] = batch
    index["files"][scenario] = {"batch": batch["id"], "status": status,
                                "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}
    live = {f["batch"] for f in index["files"].values()}
    index["batches"] = {k: v for k, v in index["batches"].items() if k in live}
    folder.stage("index.json").write_text(json.dumps(index, indent=2) + "\n")
    folder.commit("index")


def default_output_interval(duration: float, dt: float) -> float | None:
    """The CSV's default sample interval (s): 10 ms, what the figures need, where it is a
    whole number of steps within the run; else None (every step)."""
    from cosim.config import is_multiple

    return DEFAULT_OUTPUT_INTERVAL if (DEFAULT_OUTPUT_INTERVAL <= duration * (1 + 1e-9)
                                       and is_multiple(DEFAULT_OUTPUT_INTERVAL, dt)) else None


#: s, the CSV's default sample interval: 100 samples a second draw every figure.
DEFAULT_OUTPUT_INTERVAL = 0.01

#: The table's columns: heading, metric, format (11 columns each; 90 in all).
_COLUMNS = (("overshoot_m", "overshoot_m", ".4g"), ("settling_s", "settling_time_s", ".4g"),
            ("rms_m", "rms_error_m", ".4g"), ("max_m", "max_abs_error_m", ".4g"),
            ("saturated", "saturation_fraction", ".4g"), ("wall_s", "wall_time_s", ".3g"))


def _print_table(rows, not_run: list[str]) -> None:
    """The metrics of each scenario, aligned in under 100 columns, with its status; the
    scenarios a stop left out are listed as not run."""
    width = max([len("scenario"), *(len(r[0]) for r in rows), *map(len, not_run)]) + 2

    def cell(metric: str, fmt: str, v) -> str:
        if v is None:
            return f"{'never' if metric == 'settling_time_s' else 'n/a':>11}"
        return f"{v:>11{fmt}}"

    print(f"{'scenario':<{width}}" + "".join(f"{h:>11}" for h, _, _ in _COLUMNS)
          + "  status")
    for name, m, info in rows:
        d = m.as_dict()
        print(f"{name:<{width}}" + "".join(cell(c, f, d[c]) for _, c, f in _COLUMNS)
              + f"  {info.status}")
    for name in not_run:
        print(f"{name:<{width}}" + f"{'':>{11 * len(_COLUMNS)}}  not run")
