"""How precise the LFM law can be, at what control activity, on which tether.

``python -m cosim study precision`` runs the study of docs/precision.md as two campaigns
(:mod:`cosim.campaign`: Dask, the SQLite store, resumed where a run is missing):

- ``criterion/``: the step and the harmonic task, every combination of k log-spaced
  over criterion (13)'s range for the nominal plant (:data:`K_POINTS` values), h from
  criterion (14) at zeta in :data:`ZETAS`, white measurement noise of :data:`NOISES`,
  and the three tethers (quasi-static, damped quasi-static, dynamic);
- ``paper/``: the paper's k = 24.8, h = 21.2 on the same tasks, noises and tethers,
  to mark on the figures.

Then it writes ``precision.json`` (every curve and the goals), ``precision.md`` and one
figure per task, ``frontier_step.png`` and ``frontier_harmonic.png``: precision against
control activity (the total variation of u per second), one curve per noise level and
tether, the paper's gains and the criterion's k_min marked.

The precision of a run is, on the harmonic task, its RMS error after the first lobe
(over the unsaturated samples of that window on the dynamic tether, where the thruster's
limit is the cable's, not the law's: the saturated time is given beside it); on the step
task, its largest error at the end of a half-period.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from typing import Any

from cosim.campaign.spec import CampaignSpec, Distribution

__all__ = ["GOALS", "K_POINTS", "NOISES", "TETHERS", "ZETAS", "analyse", "k_grid", "specs",
           "write_outputs"]

K_POINTS = 12
ZETAS = (1.0, 1.5)
NOISES = (0.0, 0.01, 0.02, 0.05)  # m, standard deviation of the noise on y
#: ``tether_model`` -> name, in the order of the curves.
TETHERS = {0: "quasi-static", 2: "damped quasi-static", 1: "dynamic"}
#: The goals of docs/precision.md (SI units).
GOALS = {"harmonic_rms_quasi_static_m": 0.02, "step_end_quasi_static_m": 0.005,
         "activity_budget_per_s": 20.0, "noise_for_budget_m": 0.02,
         "harmonic_rms_dynamic_m": 0.05}


def k_grid(n: int = K_POINTS) -> list[float]:
    """``n`` gains (1/m) log-spaced over criterion (13)'s range for the nominal plant,
    to four figures, the ends rounded inward (so every one lies inside the range)."""
    from cosim.gains import gains_for

    t = gains_for("criterion").tuning
    lo, hi = t.k_min, t.k_max
    out = []
    for i in range(n):
        k = lo * (hi / lo) ** (i / (n - 1))
        digits = 3 - math.floor(math.log10(k))
        scale = 10.0 ** digits
        r = round(k * scale) / scale
        if r < lo:
            r = math.ceil(k * scale) / scale
        if r > hi:
            r = math.floor(k * scale) / scale
        out.append(float(f"{r:.4g}"))
    return out


def specs(quick: bool = False) -> tuple[CampaignSpec, CampaignSpec]:
    """The two campaigns: over the criterion's range, and the paper's gains. ``quick``:
    a small version (3 gains, one zeta, no noise and 2 cm, the quasi-static tether, 20 s
    runs) for a test."""
    ks = k_grid(3 if quick else K_POINTS)
    zetas = ZETAS[:1] if quick else ZETAS
    noises = (0.0, 0.02) if quick else NOISES
    tethers = (0,) if quick else tuple(TETHERS)
    duration = 20.0 if quick else 100.0
    common = [Distribution("run.noise_std", "choice" if len(noises) > 1 else "fixed",
                           tuple(noises)),
              Distribution("plant.tether_model", "choice" if len(tethers) > 1 else "fixed",
                           tuple(float(t) for t in tethers))]
    sweep = (Distribution("regulator.k", "choice", tuple(ks)),
             Distribution("run.zeta", "choice" if len(zetas) > 1 else "fixed", tuple(zetas)),
             *common)
    criterion = CampaignSpec(scenarios=("step", "harmonic"), controllers=("lfm",),
                             vary=sweep, design="grid", samples=_combinations(sweep),
                             duration=duration)
    paper = CampaignSpec(scenarios=("step", "harmonic"), controllers=("lfm",),
                         vary=tuple(common), design="grid",
                         samples=_combinations(common), duration=duration, gains="paper")
    return criterion, paper


def _combinations(vary) -> int:
    n = 1
    for d in vary:
        n *= len(d.args) if d.kind == "choice" else 1
    return n


@dataclass(frozen=True)
class Point:
    """One run of the study on a curve (SI units)."""

    k: float
    h: float | None
    precision_m: float | None
    activity_per_s: float | None
    u_rate_rms_per_s: float | None
    saturation: float | None
    energy_J: float | None
    status: str


def _precision(row: dict, task: str, tether: int) -> float | None:
    if task == "harmonic":
        key = "rms_error_unsaturated_m" if tether == 1 else "rms_error_m"
        return row.get(key)
    return row.get("max_segment_end_error_m")


def _point(row: dict, task: str, tether: int) -> Point:
    return Point(k=float(row.get("regulator.k") or 24.8), h=None,
                 precision_m=_precision(row, task, tether),
                 activity_per_s=row.get("u_variation_per_s"),
                 u_rate_rms_per_s=row.get("u_rate_rms_per_s"),
                 saturation=row.get("saturation_fraction"), energy_J=row.get("energy_J"),
                 status=row["status"])


def analyse(criterion_rows: list[dict], paper_rows: list[dict]) -> dict[str, Any]:
    """The curves (task, tether, noise, zeta -> points in k) and the goals."""
    from cosim.gains import gains_for

    tuning = gains_for("criterion").tuning
    curves: dict[str, Any] = {}
    for task in ("step", "harmonic"):
        for tether in TETHERS:
            for noise in NOISES:
                paper = [r for r in paper_rows if r["scenario"] == task
                         and int(r["plant.tether_model"]) == tether
                         and r["run.noise_std"] == noise]
                for zeta in ZETAS:
                    rows = sorted((r for r in criterion_rows if r["scenario"] == task
                                   and int(r["plant.tether_model"]) == tether
                                   and r["run.noise_std"] == noise
                                   and float(r.get("run.zeta", 1.0)) == zeta),
                                  key=lambda r: r["regulator.k"])
                    if not rows:
                        continue
                    points = [replace(p, h=2 * zeta * math.sqrt(p.k / tuning.alpha2_min))
                              for p in (_point(r, task, tether) for r in rows)]
                    curves[f"{task}|{tether}|{noise:g}|{zeta:g}"] = {
                        "task": task, "tether": TETHERS[tether], "tether_model": tether,
                        "noise_std_m": noise, "zeta": zeta,
                        "points": [p.__dict__ for p in points],
                        "paper": _point(paper[0], task, tether).__dict__ if paper else None}
    return {"criterion": {"k_min": tuning.k_min, "k_max": tuning.k_max,
                          "alpha2_min": tuning.alpha2_min, "alpha2_max": tuning.alpha2_max},
            "curves": curves, "goals": _goals(curves)}


def _best(curves: dict, task: str, tether: int, noise: float, budget: float = math.inf):
    """The point of least precision error over both zetas within the activity budget."""
    best = None
    for c in curves.values():
        if (c["task"], c["tether_model"], c["noise_std_m"]) != (task, tether, noise):
            continue
        for p in c["points"]:
            if p["precision_m"] is None or p["status"] != "completed":
                continue
            if p["activity_per_s"] is None or p["activity_per_s"] > budget:
                continue
            if best is None or p["precision_m"] < best[0]["precision_m"]:
                best = (p, c["zeta"])
    return None if best is None else {**best[0], "zeta": best[1]}


def _least_activity(curves: dict, task: str, tether: int, noise: float):
    pts = [(p, c["zeta"]) for c in curves.values()
           if (c["task"], c["tether_model"], c["noise_std_m"]) == (task, tether, noise)
           for p in c["points"] if p["activity_per_s"] is not None]
    p, z = min(pts, key=lambda x: x[0]["activity_per_s"]) if pts else (None, None)
    return None if p is None else {**p, "zeta": z}


def _goals(curves: dict) -> dict[str, Any]:
    g = GOALS
    harm_qs = _best(curves, "harmonic", 0, 0.0)
    step_qs = _best(curves, "step", 0, 0.0)
    noisy = _best(curves, "harmonic", 0, g["noise_for_budget_m"], g["activity_budget_per_s"])
    quietest = _least_activity(curves, "harmonic", 0, g["noise_for_budget_m"])
    dyn = _best(curves, "harmonic", 1, 0.0)
    return {
        "harmonic_quasi_static": {"best": harm_qs, "goal_m": g["harmonic_rms_quasi_static_m"],
                                  "met": bool(harm_qs and harm_qs["precision_m"]
                                              <= g["harmonic_rms_quasi_static_m"])},
        "step_quasi_static": {"best": step_qs, "goal_m": g["step_end_quasi_static_m"],
                              "met": bool(step_qs and step_qs["precision_m"]
                                          <= g["step_end_quasi_static_m"])},
        "harmonic_noise_budget": {"best": noisy, "least_activity": quietest,
                                  "budget_per_s": g["activity_budget_per_s"],
                                  "noise_std_m": g["noise_for_budget_m"],
                                  "met": noisy is not None},
        "harmonic_dynamic": {"best": dyn, "goal_m": g["harmonic_rms_dynamic_m"],
                             "met": bool(dyn and dyn["precision_m"]
                                         <= g["harmonic_rms_dynamic_m"])},
    }


def plot_frontiers(analysis: dict[str, Any], path_of) -> list[str]:
    """One figure per task, to ``path_of(name)``: precision against activity, a curve per
    noise and tether (zeta = 1 solid, 1.5 dashed), k_min and the paper's gains marked.
    Returns the figures' stems."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    colours = dict(zip(NOISES, ("tab:blue", "tab:green", "tab:orange", "tab:red"), strict=True))
    for task, label in (("harmonic", "harmonic task: RMS error after the first lobe (m)"),
                        ("step", "step task: largest error at the end of a half-period (m)")):
        fig, axes = plt.subplots(1, len(TETHERS), figsize=(15, 5), sharey=True)
        for ax, (tether, tname) in zip(axes, TETHERS.items(), strict=True):
            for c in analysis["curves"].values():
                if c["task"] != task or c["tether_model"] != tether:
                    continue
                pts = [p for p in c["points"] if p["precision_m"] and p["activity_per_s"]]
                if not pts:
                    continue
                colour = colours[c["noise_std_m"]]
                ax.plot([p["activity_per_s"] for p in pts], [p["precision_m"] for p in pts],
                        "-" if c["zeta"] == 1.0 else "--", color=colour, marker=".",
                        label=f"noise {100 * c['noise_std_m']:g} cm, zeta {c['zeta']:g}")
                if c["zeta"] == 1.0:
                    first = pts[0]
                    ax.plot(first["activity_per_s"], first["precision_m"], "o", color=colour,
                            mfc="none", ms=10)
                    paper = c["paper"]
                    if paper and paper["precision_m"] and paper["activity_per_s"]:
                        ax.plot(paper["activity_per_s"], paper["precision_m"], "x",
                                color=colour, ms=10, mew=2)
            budget = GOALS["activity_budget_per_s"]
            ax.axvline(budget, color="grey", ls=":", lw=1.5)
            ax.text(budget, 0.98, f" budget {budget:g}/s", transform=ax.get_xaxis_transform(),
                    va="top", fontsize=8, color="grey")
            goal = {("harmonic", 0): GOALS["harmonic_rms_quasi_static_m"],
                    ("harmonic", 1): GOALS["harmonic_rms_dynamic_m"],
                    ("step", 0): GOALS["step_end_quasi_static_m"]}.get((task, tether))
            if goal is not None:
                ax.axhline(goal, color="grey", ls="-.", lw=1)
                ax.text(0.01, goal, f" goal {1000 * goal:g} mm", va="bottom", fontsize=8,
                        color="grey", transform=ax.get_yaxis_transform())
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{tname} tether" + (" (unsaturated samples)" if tether == 1
                                              and task == "harmonic" else ""))
            ax.set_xlabel("control activity: total variation of u per second (1/s)")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].set_ylabel(label)
        axes[-1].legend(fontsize=7, loc="best")
        fig.suptitle(f"{task}: precision against control activity, k over criterion (13)'s "
                     f"range [{analysis['criterion']['k_min']:.3g}, "
                     f"{analysis['criterion']['k_max']:.4g}] 1/m, h by (14); "
                     "o = k_min, x = the paper's k = 24.8", fontsize=10)
        fig.tight_layout()
        fig.savefig(path_of(f"frontier_{task}.png"), dpi=110)
        plt.close(fig)
        written.append(f"frontier_{task}")
    return written


def _cell(x: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "n/a" if x is None else f"{scale * x:.{digits}f}"


def markdown(analysis: dict[str, Any]) -> str:
    """The study's tables: per task, tether and noise, each k's precision and activity
    at zeta = 1, and the goals."""
    lines = ["# Precision study", ""]
    for task in ("harmonic", "step"):
        unit = ("RMS error after the first lobe" if task == "harmonic"
                else "largest error at the end of a half-period")
        lines += [f"## {task} task: {unit} (mm) / total variation of u (1/s), zeta = 1", ""]
        ks = None
        for tether, tname in TETHERS.items():
            for noise in NOISES:
                c = analysis["curves"].get(f"{task}|{tether}|{noise:g}|1")
                if c is None:
                    continue
                if ks is None:
                    ks = [p["k"] for p in c["points"]]
                    lines += ["| tether | noise | paper k = 24.8 | "
                              + " | ".join(f"k = {k:g}" for k in ks) + " |",
                              "| --- | ---: | ---: | " + " | ".join("---:" for _ in ks) + " |"]
                paper = c["paper"] or {}
                lines.append(f"| {tname} | {100 * noise:g} cm | "
                             f"{_cell(paper.get('precision_m'), 1000)} / "
                             f"{_cell(paper.get('activity_per_s'), 1, 2)} | "
                             + " | ".join(f"{_cell(p['precision_m'], 1000)} / "
                                          f"{_cell(p['activity_per_s'], 1, 2)}"
                                          for p in c["points"]) + " |")
        lines.append("")
    lines += ["## Goals", "", "```json", json.dumps(analysis["goals"], indent=2), "```", ""]
    return "\n".join(lines)


def write_outputs(analysis: dict[str, Any], folder) -> None:
    """``precision.json``, ``precision.md`` and the figures into the held output
    ``folder`` (:class:`cosim.outputs.OutputFolder`)."""
    folder.stage("precision.json").write_text(json.dumps(analysis, indent=2) + "\n")
    folder.stage("precision.md").write_text(markdown(analysis))
    folder.commit("precision")
    for stem in plot_frontiers(analysis, folder.stage):
        folder.commit(stem)
