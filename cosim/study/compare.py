"""Every regulator on every scenario: the table, the overlaid figures, the summary.

``python -m cosim compare`` writes into ``results/compare/``: ``table.csv`` and
``table.md`` (one row per scenario and regulator), ``compare.json`` (the same with run
metadata) and ``<scenario>.png`` (depth and control of all regulators overlaid); with
``--docs`` it also puts the Markdown table into a marked section of that file.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cosim import stopping
from cosim.master import check_run, run_cosimulation
from cosim.outputs import OutputFolder
from cosim.progress import Tracker
from cosim.regulators import REGULATORS
from cosim.results import SimulationResult, json_safe
from cosim.study.plots import drawn_rows, plot_comparison
from cosim.study.scenarios import SCENARIOS

_PLOT_EVERY = 10  # samples kept for the figures (10 ms at the default step)

__all__ = ["ComparisonRow", "check_comparison", "effort", "run_comparison", "update_docs"]

DOCS_BEGIN = "<!-- compare:begin (written by python -m cosim compare --docs) -->"
DOCS_END = "<!-- compare:end -->"


@dataclass(frozen=True)
class ComparisonRow:
    """Figures of merit of one regulator on one scenario (SI units)."""

    scenario: str
    regulator: str
    status: str
    overshoot_m: float
    settling_time_s: float | None
    rms_error_m: float | None
    max_abs_error_m: float | None
    effort_rms_u: float
    u_variation_per_s: float
    saturation_fraction: float | None


def effort(result: SimulationResult) -> tuple[float, float]:
    """Control effort: RMS of ``u`` (1) and its total variation per second (1/s)."""
    u, t = result["u"], result.time
    if len(u) < 2:
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(u * u))), float(np.sum(np.abs(np.diff(u))) / (t[-1] - t[0]))


def _configs(fmu_dir: Path, scenarios: list[str], regulators: list[str], duration: float,
             dt: float):
    for s_name in scenarios:
        for r_name in regulators:
            choice = REGULATORS[r_name]
            config = SCENARIOS[s_name].config(choice.parameters, duration=duration, dt=dt)
            yield s_name, r_name, fmu_dir / f"{choice.fmu}.fmu", fmu_dir / "RovPlant.fmu", config


def check_comparison(fmu_dir: Path, *, scenarios: list[str], regulators: list[str],
                     duration: float = 100.0, dt: float = 0.001) -> None:
    """Check every run of the comparison before any starts (see :func:`check_run`)."""
    for _, _, reg, plant, config in _configs(fmu_dir, scenarios, regulators, duration, dt):
        check_run(reg, plant, config)


def run_comparison(fmu_dir: Path, folder: OutputFolder, *, scenarios: list[str],
                   regulators: list[str], duration: float = 100.0, dt: float = 0.001,
                   plots: bool = True, tracker: Tracker | None = None,
                   ) -> list[ComparisonRow]:
    """Run each regulator FMU of ``regulators`` with ``RovPlant.fmu`` on each scenario,
    writing into the held output ``folder``.

    A run that fails part-way gives its metrics over what it computed and status
    ``failed``; the comparison goes on. A stop signal ends it after the run in progress
    (its row says ``interrupted``); the tables then hold the runs done. ``tracker``
    shows each run's progress and its row as it ends.
    """
    rows: list[ComparisonRow] = []
    runs = {}
    traces_of: dict[str, dict] = {s: {} for s in scenarios}
    for s_name, r_name, reg, plant, config in _configs(fmu_dir, scenarios, regulators,
                                                       duration, dt):
        if stopping.received() is not None:
            break
        choice = REGULATORS[r_name]
        traces = traces_of[s_name]
        progress = (tracker.item(f"{s_name}/{r_name}", config.steps, config.dt)
                    if tracker is not None else False)
        result = run_cosimulation(reg, plant, config, progress=progress)
        m = result.metrics
        rms_u, tv = effort(result)
        row = ComparisonRow(s_name, r_name, str(result.info.status), m.overshoot_m,
                            m.settling_time_s, m.rms_error_m, m.max_abs_error_m, rms_u, tv,
                            m.saturation_fraction)
        rows.append(row)
        runs[f"{s_name}/{r_name}"] = {"stop_reason": result.info.stop_reason,
                                      "wall_time_s": result.info.wall_time_s,
                                      "regulator_parameters": choice.parameters}
        if tracker is not None:
            settling = "never" if m.settling_time_s is None else f"{m.settling_time_s:.2f} s"
            tracker.say(f"{progress.label}: overshoot {m.overshoot_m:.3f} m, settling "
                        f"{settling}, rms {_cell(m.rms_error_m, 4)} m "
                        f"({result.info.wall_time_s:.1f} s, {result.info.status})")
        sl = slice(0, drawn_rows(result), _PLOT_EVERY)
        traces[r_name] = (result.time[sl], result["y"][sl], result["u"][sl], result["y_g"][sl])
        if plots and len(traces) == len(regulators):
            sc = SCENARIOS[s_name]
            first = next(iter(traces.values()))
            plot_comparison(folder.stage(f"{s_name}.png"), f"{sc.name}: {sc.description}",
                            (first[0], first[3]),
                            {REGULATORS[r].label: tr[:3] for r, tr in traces.items()})
            folder.commit(s_name)
    _write_tables(folder, rows, runs, duration, dt)
    return rows


def _cell(x: float | None, digits: int, undefined: str = "n/a") -> str:
    return undefined if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def markdown_table(rows: list[ComparisonRow]) -> str:
    """The table as Markdown (one row per scenario and regulator)."""
    head = ("| scenario | regulator | overshoot (m) | settling (s) | RMS error (m) | "
            "max error (m) | RMS u | u variation (1/s) | saturated | status |\n"
            "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |\n")
    lines = [f"| {r.scenario} | {REGULATORS[r.regulator].label} | {_cell(r.overshoot_m, 3)} | "
             f"{_cell(r.settling_time_s, 1, 'never')} | {_cell(r.rms_error_m, 4)} | "
             f"{_cell(r.max_abs_error_m, 3)} | {_cell(r.effort_rms_u, 3)} | "
             f"{_cell(r.u_variation_per_s, 2)} | {_cell(100 * r.saturation_fraction, 0)} % | "
             f"{r.status} |" for r in rows]
    return head + "\n".join(lines) + "\n"


def _write_tables(folder: OutputFolder, rows, runs, duration, dt) -> None:
    fields = list(asdict(rows[0])) if rows else []
    with folder.stage("table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))
    folder.stage("table.md").write_text(markdown_table(rows))
    folder.commit("table")
    folder.stage("compare.json").write_text(json.dumps(json_safe(
        {"duration_s": duration, "dt_s": dt, "rows": [asdict(r) for r in rows], "runs": runs}),
        indent=2) + "\n")
    folder.commit("compare")


def update_docs(path: Path, rows: list[ComparisonRow], note: str) -> None:
    """Replace the marked section of ``path`` (appended if absent) with the table."""
    text = path.read_text() if path.is_file() else ""
    block = f"{DOCS_BEGIN}\n{note}\n\n{markdown_table(rows)}{DOCS_END}"
    if DOCS_BEGIN in text and DOCS_END in text:
        start = text.index(DOCS_BEGIN)
        end = text.index(DOCS_END) + len(DOCS_END)
        text = text[:start] + block + text[end:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text)
