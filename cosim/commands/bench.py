"""``python -m cosim bench``: speed against the FMI floor and other masters."""

from __future__ import annotations

import argparse
import json

from cosim.commands.common import (
    CliError,
    Formatter,
    RunError,
    built_fmus,
    count,
    fmu_dir_option,
    json_target,
    quiet_option,
    say,
)

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    """Add ``bench`` to the subcommands ``sub``."""
    p = sub.add_parser("bench", help="speed benchmark against the FMI floor and other masters",
                       formatter_class=Formatter,
                       description="Time the step experiment through the plain models, raw FMI "
                                   "calls, our master (in this process, and as a whole `python "
                                   "-m cosim run`), ecospy and libcosimpy (the SSP run to the "
                                   "end in one call, and fed from Python each step), "
                                   "interleaved.")
    p.add_argument("--steps", type=count, default=100_000, help="steps of 1 ms")
    p.add_argument("--repeats", type=count, default=3, help="repetitions (median reported)")
    p.add_argument("--drivers", nargs="*", metavar="NAME", help="subset of the drivers")
    p.add_argument("--json", metavar="PATH", help="also write the report as JSON")
    fmu_dir_option(p)
    quiet_option(p)
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Run the drivers interleaved and print microseconds per step and ratios."""
    from cosim.study.bench import DRIVERS, DriverError, run_benchmark

    drivers = tuple(args.drivers) if args.drivers else DRIVERS
    unknown = set(drivers) - set(DRIVERS)
    if unknown:
        raise CliError(f"unknown driver(s) {sorted(unknown)}: valid are {', '.join(DRIVERS)}")
    target = json_target(args.json)
    built_fmus(args.fmu_dir, args.quiet)
    try:
        result = run_benchmark(args.fmu_dir / "Regulator.fmu", args.fmu_dir / "RovPlant.fmu",
                               steps=args.steps, repeats=args.repeats, drivers=drivers,
                               report=None if args.quiet else say)
    except DriverError as exc:
        raise CliError(str(exc)) from None
    _print(result)
    if target is not None:
        try:
            target.write_text(json.dumps(result, indent=2) + "\n")
        except OSError as exc:
            raise RunError(f"writing {target} failed: {exc.strerror or exc} (the results "
                            "are printed above)") from None
    return 0


def _print(result: dict) -> None:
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
