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

__all__ = ["ComparisonRow", "check_comparison", "check_docs", "effort", "read_docs",
           "run_comparison", "update_docs"]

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


def _runs(fmu_dir: Path, scenarios: list[str], regulators: list[str], duration: float,
          dt: float, gains: str, preset: str | None):
    for s_name in scenarios:
        for r_name in regulators:
            planned = SCENARIOS[s_name].run(r_name, gains=gains, preset=preset,
                                            duration=duration, dt=dt)
            yield (s_name, r_name, fmu_dir / f"{REGULATORS[r_name].fmu}.fmu",
                   fmu_dir / "RovPlant.fmu", planned)


def comparison_plan(fmu_dir: Path, *, scenarios: list[str], regulators: list[str],
                    duration: float = 100.0, dt: float = 0.001, gains: str = "criterion",
                    preset: str | None = None) -> list[tuple[int, str]]:
    """Each run's steps and kind, in the order :func:`run_comparison` runs them (for a
    :class:`~cosim.progress.Tracker`)."""
    return [(planned.config.steps, planned.kind) for *_, planned in
            _runs(fmu_dir, scenarios, regulators, duration, dt, gains, preset)]


def check_comparison(fmu_dir: Path, *, scenarios: list[str], regulators: list[str],
                     duration: float = 100.0, dt: float = 0.001, gains: str = "criterion",
                     preset: str | None = None) -> None:
    """Check every run of the comparison before any starts (see :func:`check_run`; the
    presets and the criterion's gains too, after the rest)."""
    for chosen in dict.fromkeys(("paper", gains)):
        for _, _, reg, plant, planned in _runs(fmu_dir, scenarios, regulators, duration, dt,
                                               chosen, preset):
            check_run(reg, plant, planned.config)


def run_comparison(fmu_dir: Path, folder: OutputFolder, *, scenarios: list[str],
                   regulators: list[str], duration: float = 100.0, dt: float = 0.001,
                   plots: bool = True, tracker: Tracker | None = None,
                   gains: str = "criterion", preset: str | None = None,
                   ) -> list[ComparisonRow]:
    """Run each regulator FMU of ``regulators`` with ``RovPlant.fmu`` on each scenario,
    writing into the held output ``folder``; the LFM law's gains are ``gains``'s for
    each scenario's plant (or ``preset``'s: see :meth:`Scenario.run`).

    A run that fails part-way gives its metrics over what it computed and status
    ``failed``; the comparison goes on. A stop signal ends it after the run in progress
    (its row says ``interrupted``); the tables then hold the runs done. ``tracker``
    shows each run's progress and its row as it ends.
    """
    rows: list[ComparisonRow] = []
    runs = {}
    traces_of: dict[str, dict] = {s: {} for s in scenarios}
    for s_name, r_name, reg, plant, planned in _runs(fmu_dir, scenarios, regulators,
                                                     duration, dt, gains, preset):
        if stopping.received() is not None:
            break
        config = planned.config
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
                                      "regulator_parameters": config.regulator_parameters,
                                      **planned.record()}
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


def read_docs(path: Path) -> str:
    """The text of ``path`` for :func:`update_docs` ("" if it does not exist yet); raises
    ConfigError for a file that is not UTF-8 text (checked before any run is spent)."""
    from cosim.errors import ConfigError

    if not path.exists():
        return ""
    if not path.is_file():
        raise ConfigError(f"--docs {path}: not a regular file")
    try:
        return path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"--docs {path}: not UTF-8 text ({exc.reason} at byte "
                          f"{exc.start}); the table goes into a Markdown file") from None


def _docs_section(text: str) -> tuple[str | None, dict[tuple[str, str], str]]:
    """The note and the table's lines, keyed by (scenario, regulator label), of the
    marked section of ``text`` (None and {} without one)."""
    if DOCS_BEGIN not in text or DOCS_END not in text:
        return None, {}
    body = text[text.index(DOCS_BEGIN) + len(DOCS_BEGIN):text.index(DOCS_END)]
    lines = body.strip("\n").splitlines()
    note = lines[0] if lines and not lines[0].startswith("|") else None
    rows = {}
    for line in lines:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(cells) > 2 and cells[0] not in ("scenario", "---"):
            rows[cells[0], cells[1]] = line
    return note, rows


def check_docs(path: Path, note: str, scenarios: list[str], regulators: list[str]) -> None:
    """Refuse, before running, a ``--docs`` file whose table the runs could not update
    consistently: not UTF-8, or rows measured otherwise (its note differs from ``note``)
    that this subset of scenarios and regulators would leave beside the new ones."""
    from cosim.errors import ConfigError

    old_note, old_rows = _docs_section(read_docs(path))
    if old_note is None or old_note == note:
        return
    ours = {(s, REGULATORS[r].label) for s in scenarios for r in regulators}
    kept = sorted(set(old_rows) - ours)
    if kept:
        raise ConfigError(f"--docs {path}: its table was measured otherwise ({old_note!r}); "
                          f"this run would leave {len(kept)} of its rows (e.g. {kept[0][0]}, "
                          f"{kept[0][1]}) beside rows measured now: run every scenario and "
                          "regulator, or with the same --duration and --dt")


def update_docs(path: Path, rows: list[ComparisonRow], note: str) -> None:
    """Put the table into the marked section of ``path`` (appended if absent): the rows
    of ``rows`` replace the same scenario and regulator's, the others stay (a subset
    updates only its own rows); rows in scenario, then regulator order."""
    text = read_docs(path)
    _, table = _docs_section(text)
    new = markdown_table(rows).splitlines()
    head, lines = new[:2], new[2:]
    for r, line in zip(rows, lines, strict=True):
        table[r.scenario, REGULATORS[r.regulator].label] = line
    order = {name: i for i, name in enumerate(SCENARIOS)}
    labels = {spec.label: i for i, spec in enumerate(REGULATORS.values())}
    keys = sorted(table, key=lambda k: (order.get(k[0], len(order)), k[0],
                                        labels.get(k[1], len(labels)), k[1]))
    body = "\n".join([*head, *(table[k] for k in keys)]) + "\n"
    block = f"{DOCS_BEGIN}\n{note}\n\n{body}{DOCS_END}"
    if DOCS_BEGIN in text and DOCS_END in text:
        start = text.index(DOCS_BEGIN)
        end = text.index(DOCS_END) + len(DOCS_END)
        text = text[:start] + block + text[end:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(text, encoding="utf-8")
