"""A campaign's analysis: per scenario and regulator the distribution of each metric,
the probability of meeting a spec, figures (ECDFs, each metric against each varied
parameter) and a sensitivity ranking (Spearman rank correlation), as Markdown and JSON.

Percentiles use the inverted CDF (each is a value some run had; no interpolation), so
a settling time that never came (``null``, taken as +inf) shows as "never". Failed runs
count against the spec and are left out of the percentiles; the table says how many.
The energy drawn is not in a campaign's rows (only in a single run's JSON), so none is
given.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["METRICS_REPORTED", "PERCENTILES", "PROBABILITIES", "summarize", "write_report"]

#: Metric -> (label, unit) of the report's tables and figures.
METRICS_REPORTED = {
    "overshoot_m": ("overshoot", "m"),
    "settling_time_s": ("settling time", "s"),
    "rms_error_m": ("RMS error after transients", "m"),
    "max_abs_error_m": ("max error after transients", "m"),
    "max_segment_end_error_m": ("largest error at the end of a half-period", "m"),
    "saturation_fraction": ("time saturated", "1"),
}
PERCENTILES = (5, 50, 95)
#: "Within 5 cm" and "within 1 cm": the largest error at the end of a half-period of a
#: step task; "RMS within 2 cm": the RMS error after the transients (of the first lobe on
#: the harmonic task). Each probability is null where its metric is undefined for every
#: run of the group (no half-periods on the harmonic task).
END_ERROR_SPECS_M = (0.05, 0.01)
RMS_SPEC_M = 0.02
#: The probabilities of the report: key -> (metric, bound in m, column title).
PROBABILITIES = {
    "p_end_error_within_5cm": ("max_segment_end_error_m", 0.05, "P(within 5 cm)"),
    "p_end_error_within_1cm": ("max_segment_end_error_m", 0.01, "P(within 1 cm)"),
    "p_rms_within_2cm": ("rms_error_m", RMS_SPEC_M, "P(RMS <= 2 cm)"),
}


def _values(rows: list[dict], metric: str) -> np.ndarray:
    out = []
    for r in rows:
        v = r.get(metric)
        out.append(math.inf if v is None and metric == "settling_time_s" else
                   (math.nan if v is None else float(v)))
    return np.asarray(out, dtype=float)


def _meets(r: dict, spec_overshoot: float, spec_settling: float) -> bool:
    return (r["status"] == "completed" and r.get("overshoot_m") is not None
            and r["overshoot_m"] <= spec_overshoot
            and r.get("settling_time_s") is not None and r["settling_time_s"] <= spec_settling)


def _has_half_periods(scenario: str) -> bool:
    """Whether the scenario's task is the step task (its jumps end half-periods)."""
    from cosim.study.scenarios import SCENARIOS

    sc = SCENARIOS.get(scenario)
    return sc is None or sc.task.kind == "step"


def summarize(rows: list[dict], parameters: tuple[str, ...], spec_overshoot: float,
              spec_settling: float) -> dict[str, Any]:
    """The report's numbers: ``groups[scenario][controller]`` with counts, percentiles
    of every metric over the completed runs, P(spec), P(end error <= 5 cm) and the
    Spearman correlation of each metric with each varied parameter."""
    from scipy.stats import spearmanr

    groups: dict[str, dict[str, Any]] = {}
    for scenario in sorted({r["scenario"] for r in rows}):
        groups[scenario] = {}
        for controller in sorted({r["controller"] for r in rows if r["scenario"] == scenario}):
            rs = [r for r in rows if r["scenario"] == scenario and r["controller"] == controller]
            done = [r for r in rs if r["status"] == "completed"]
            g: dict[str, Any] = {"runs": len(rs), "completed": len(done),
                                 "failed": len(rs) - len(done)}
            g["p_spec"] = sum(_meets(r, spec_overshoot, spec_settling) for r in rs) / len(rs)
            stepped = _has_half_periods(scenario)
            for key, (metric, bound, _) in PROBABILITIES.items():
                # A half-period's end is a step task's: the harmonic task's one "segment"
                # ends where the run does, at no particular point of the wave.
                defined = (any(r.get(metric) is not None for r in done)
                           and (stepped or metric != "max_segment_end_error_m"))
                g[key] = (sum(r["status"] == "completed" and r.get(metric) is not None
                              and r[metric] <= bound for r in rs) / len(rs)
                          if defined else None)
            g["percentiles"], g["spearman"] = {}, {}
            for metric in METRICS_REPORTED:
                x = _values(done, metric)
                x = x[~np.isnan(x)]
                g["percentiles"][metric] = (
                    {f"p{q}": float(np.percentile(x, q, method="inverted_cdf"))
                     for q in PERCENTILES} if len(x) else None)
                g["spearman"][metric] = {}
                for p in parameters:
                    # "never" (+inf) ranks last: the worst settling, as it should.
                    pv = np.array([float(r[p]) for r in done])
                    mv = _values(done, metric)
                    ok = ~np.isnan(mv)
                    rho = None
                    if ok.sum() >= 3 and len(set(pv[ok])) > 1 and len(set(mv[ok])) > 1:
                        rho = float(spearmanr(pv[ok], mv[ok]).statistic)
                    g["spearman"][metric][p] = None if rho is None or math.isnan(rho) else rho
            groups[scenario][controller] = g
    return {"spec_overshoot_m": spec_overshoot, "spec_settling_s": spec_settling,
            "end_error_specs_m": list(END_ERROR_SPECS_M), "rms_spec_m": RMS_SPEC_M,
            "groups": groups}


def _cell(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if math.isinf(x):
        return "never"
    return f"{x:.{digits}g}"


def _markdown(summary: dict[str, Any], spec: dict, parameters: tuple[str, ...],
              figures: list[str]) -> str:
    lines = [f"# Campaign {spec.get('campaign_id', '')}", "",
             *(line for w in summary.get("warnings", ()) for line in (f"**Warning:** {w}", "")),
             f"{spec['samples']} samples ({spec['design']}, seed {spec['seed']}) of "
             + (", ".join(f"`{v}`" for v in spec["vary"]) or "nothing")
             + (" (derived: " + ", ".join(f"`{d}`" for d in spec["derive"]) + ")"
                if spec["derive"] else "")
             + f"; {spec['duration']:g} s per run at dt = {spec['dt']:g} s.", "",
             f"Spec: overshoot <= {summary['spec_overshoot_m']:g} m and settling <= "
             f"{summary['spec_settling_s']:g} s; \"within 5 cm\" and \"within 1 cm\": the "
             "largest error at the end of a half-period of a step task; \"RMS <= 2 cm\": the "
             "RMS error after the transients (the first lobe of the harmonic task). "
             "Percentiles (5 / 50 / 95) over the completed runs; failed runs count against "
             "every probability; n/a where the metric is undefined (no half-periods on the "
             "harmonic task). The energy drawn is not reported.", ""]
    titles = [title for _, _, title in PROBABILITIES.values()]
    for scenario, by_ctrl in summary["groups"].items():
        lines += [f"## {scenario}", "",
                  "| regulator | runs | failed | P(spec) | " + " | ".join(titles) + " | "
                  + " | ".join(f"{METRICS_REPORTED[m][0]} ({METRICS_REPORTED[m][1]})"
                               for m in METRICS_REPORTED) + " |",
                  "| --- | ---: | ---: | ---: | " + " | ".join("---:" for _ in titles) + " | "
                  + " | ".join("---:" for _ in METRICS_REPORTED) + " |"]
        for ctrl, g in by_ctrl.items():
            cells = []
            for m in METRICS_REPORTED:
                p = g["percentiles"][m]
                cells.append("n/a" if p is None else
                             " / ".join(_cell(p[f"p{q}"]) for q in PERCENTILES))
            chances = ["n/a" if g[key] is None else f"{g[key]:.2f}" for key in PROBABILITIES]
            lines.append(f"| {ctrl} | {g['runs']} | {g['failed']} | {g['p_spec']:.2f} | "
                         + " | ".join(chances) + " | " + " | ".join(cells) + " |")
        if parameters:
            lines += ["", "Sensitivity (Spearman rank correlation with each varied parameter; "
                          "ranked by the largest |rho| over the metrics):", "",
                      "| regulator | " + " | ".join(f"`{p}`" for p in parameters) + " |",
                      "| --- | " + " | ".join("---" for _ in parameters) + " |"]
            for ctrl, g in by_ctrl.items():
                cells = []
                for p in parameters:
                    best = max(((m, g["spearman"][m][p]) for m in METRICS_REPORTED
                                if g["spearman"][m][p] is not None),
                               key=lambda mr: abs(mr[1]), default=None)
                    cells.append("n/a" if best is None else
                                 f"{best[1]:+.2f} ({METRICS_REPORTED[best[0]][0]})")
                lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)


def _save(fig, stage, name: str) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(stage(name), dpi=90)
    plt.close(fig)
    return name


def _ecdf_figure(plt, scenario: str, rs: list[dict], ctrls: list[str]):
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    for ax, metric in zip(axes.flat, METRICS_REPORTED, strict=True):
        label, unit = METRICS_REPORTED[metric]
        for i, c in enumerate(ctrls):
            x = np.sort(_values([r for r in rs if r["controller"] == c], metric))
            x = x[~np.isnan(x)]
            finite = x[np.isfinite(x)]
            if len(x):
                y = np.arange(1, len(finite) + 1) / len(x)  # "never" keeps its share
                ax.step(finite, y, where="post", color=f"C{i}", label=c)
        if unit == "m":  # millimetres to metres side by side: logarithmic above 1 mm
            ax.set_xscale("symlog", linthresh=1e-3)
        ax.set_xlabel(f"{label} ({unit})", fontsize=8)
        ax.set_ylabel("fraction of runs", fontsize=8)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{scenario}: empirical CDF of each metric ({len(rs)} completed runs; a "
                 "curve below 1 at its right end: runs that never settled)")
    return fig


def _scatter_figure(plt, scenario: str, rs: list[dict], ctrls: list[str],
                    parameters: tuple[str, ...]):
    metrics = ("overshoot_m", "settling_time_s", "max_segment_end_error_m")
    fig, axes = plt.subplots(len(metrics), len(parameters),
                             figsize=(3.2 * len(parameters) + 1.5, 2.6 * len(metrics)),
                             squeeze=False)
    for i, metric in enumerate(metrics):
        for j, p in enumerate(parameters):
            ax = axes[i, j]
            for k, c in enumerate(ctrls):
                sel = [r for r in rs if r["controller"] == c]
                ax.scatter([float(r[p]) for r in sel], _values(sel, metric), s=8,
                           color=f"C{k}", alpha=0.7, label=c)
            if metric.endswith("_m"):
                ax.set_yscale("symlog", linthresh=1e-3)
            if i == len(metrics) - 1:
                ax.set_xlabel(p, fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{metric}", fontsize=8)
            ax.grid(alpha=0.3)
    axes[0, -1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.suptitle(f"{scenario}: metrics against the varied parameters (completed runs; "
                 "settling 'never' not drawn)")
    return fig


def _figures(rows: list[dict], parameters: tuple[str, ...], stage) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for scenario in sorted({r["scenario"] for r in rows}):
        rs = [r for r in rows if r["scenario"] == scenario and r["status"] == "completed"]
        ctrls = sorted({r["controller"] for r in rs})
        names.append(_save(_ecdf_figure(plt, scenario, rs, ctrls), stage,
                           f"report.ecdf-{scenario}.png"))
        if parameters:
            names.append(_save(_scatter_figure(plt, scenario, rs, ctrls, parameters), stage,
                               f"report.scatter-{scenario}.png"))
    return names


def write_report(rows: list[dict], spec: dict, parameters: tuple[str, ...], stage,
                 warnings: tuple[str, ...] = ()) -> dict:
    """Write ``report.md``, ``report.json`` and the figures ``report.*.png`` through
    ``stage(name) -> Path`` (the held output folder's staging); returns the summary.
    ``warnings`` (what the campaign's checks found, e.g. a varied parameter that cannot
    act within the runs) head the report."""
    summary = summarize(rows, parameters, spec["spec_overshoot"], spec["spec_settling"])
    summary["warnings"] = list(warnings)
    figures = _figures(rows, parameters, stage) if rows else []
    stage("report.md").write_text(_markdown(summary, spec, parameters, figures))
    stage("report.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
