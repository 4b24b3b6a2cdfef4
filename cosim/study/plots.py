"""Figures of runs: one run in the layout of the paper's Figures 2 and 3, and the
regulators of a comparison overlaid.

Choices a reader of a report would otherwise trip on:

* the task is drawn as the step function it is, and a run that ends exactly at a
  switching instant loses its last sample in the figure: there eq. (22) gives
  sign(0) = 0, the task is ``y_g0`` for that one sample and ``u`` answers it, which draws
  a vertical spike that looks like a bug (the CSV keeps the sample);
* a control signal that chatters (measurement noise makes ``u`` travel hundreds of
  units a second) is drawn faint, with its mean over a moving window of
  :data:`SMOOTH_S` on top, so that its level and envelope can be read; with several
  regulators overlaid only the means are drawn;
* ``chi_i`` (1) and ``e_i`` (m s) differ by two orders of magnitude: each has its own axis;
* legends sit outside the axes, never on the traces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cosim.results import SimulationResult

__all__ = ["SMOOTH_S", "chatters", "drawn_rows", "events_of", "moving_mean", "plot_comparison",
           "plot_run"]

#: Window of the moving mean drawn over a chattering control signal (s).
SMOOTH_S = 0.5
#: A control signal chatters when its total variation exceeds this (1/s): the noise
#: scenario's LFM and PID runs travel 300-350 per second, every clean run and the
#: inverse-dynamics one (which reads the exact speed) at most 2.


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


_CHATTER = 20.0


def chatters(t: np.ndarray, u: np.ndarray) -> bool:
    """Whether ``u`` travels more than 20 units a second (its total variation)."""
    ok = np.isfinite(u)
    if ok.sum() < 3 or t[-1] <= t[0]:
        return False
    return float(np.abs(np.diff(u[ok])).sum()) / float(t[-1] - t[0]) > _CHATTER


def moving_mean(t: np.ndarray, x: np.ndarray, window_s: float = SMOOTH_S) -> np.ndarray:
    """Centred moving mean of ``x`` over ``window_s`` seconds (samples evenly spaced)."""
    if len(t) < 2:
        return x.copy()
    n = max(1, round(window_s / (t[1] - t[0])))
    if n >= len(x):
        return np.full_like(x, np.mean(x))
    kernel = np.ones(n) / n
    # Edges: mean over the part of the window inside the run, not zero padding.
    return np.convolve(x, kernel, mode="same") / np.convolve(np.ones_like(x), kernel, mode="same")


def drawn_rows(result: SimulationResult) -> int:
    """Rows to draw: all but a last sample taken exactly at a switching instant."""
    n = result.n
    task = result.info.task
    if n > 2 and task.kind == "step" and task.ends_segment(float(result.time[-1])):
        return n - 1
    return n


def _legend_outside(ax, **kw) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8,
              **kw)


def _plot_u(ax, t: np.ndarray, u: np.ndarray, color: str, label: str, lw: float = 1.3,
            raw: bool = True) -> None:
    """``u`` itself, or its moving mean (on the raw one drawn faint) when it chatters."""
    if chatters(t, u):
        if raw:
            ax.plot(t, u, color=color, lw=0.3, alpha=0.25, label=f"{label}, raw")
        ax.plot(t, moving_mean(t, u), color=color, lw=lw, label=f"{label}, {SMOOTH_S:g} s mean")
    else:
        ax.plot(t, u, color=color, lw=lw, label=label)


def events_of(plant_parameters: dict, duration: float) -> dict[str, float]:
    """The scenario's events within a run of ``duration`` (s): label -> time (s), from the
    plant's overrides (a payload's capture at ``t_payload``, the current's change at
    ``t_current``; the plant's defaults where the time is not overridden)."""
    from plant.rov import SWITCHED, RovParameters

    defaults = RovParameters()
    labels = {"t_payload": "payload captured", "t_current": "current changes"}
    out = {}
    for switch, acting in SWITCHED.items():
        t = float(plant_parameters.get(switch, getattr(defaults, switch)))
        if t < duration and any(float(plant_parameters.get(a, getattr(defaults, a)))
                                for a in acting):
            out[labels[switch]] = t
    return out


def plot_run(result: SimulationResult, path: Path, title: str,
             events: dict[str, float] | None = None) -> None:
    """Panel a: task, position (and the measurement when it is noisy); panel b: the
    tracking error's magnitude on a log scale (the millimetre end errors show); panel c:
    the control signal, with a strip above it where it saturates; panel d: the
    integrators, each on its own axis (left out for a regulator without them).
    ``events`` (label -> time, s) are marked on every panel."""
    plt = _pyplot()
    end = drawn_rows(result)
    t = result.time[:end]
    sig = {name: result[name][:end] for name in ("y_g", "y", "y_m", "u", "saturated",
                                                   "chi_i", "e_i")}
    has_int = np.isfinite(sig["chi_i"]).any() or np.isfinite(sig["e_i"]).any()
    n = 4 if has_int else 3
    fig, axes = plt.subplots(n, 1, figsize=(10.5, 11.5 if has_int else 9), sharex=True,
                             height_ratios=[1.3, 0.8, 1.0, 0.8][:n])
    ax_a, ax_err, ax_b = axes[0], axes[1], axes[2]
    if result.info.noise_std_m > 0:
        ax_a.plot(t, sig["y_m"], color="0.6", lw=0.3, alpha=0.6,
                  label=f"measured $y_m$ (noise {result.info.noise_std_m * 100:g} cm std)")
    ax_a.plot(t, sig["y_g"], "k--", lw=1.2, drawstyle="steps-post", label="task $y_g$")
    ax_a.plot(t, sig["y"], "C0", lw=1.5, label="position $y$")
    ax_a.set_ylabel("vertical position y (m, up)")
    ax_a.set_title("a - given and actual values of the controlled variable")
    _legend_outside(ax_a)
    ax_a.grid(alpha=0.3)

    err = np.abs(sig["y_g"] - sig["y"])
    ax_err.semilogy(t, np.maximum(err, 1e-6), "C4", lw=1.0, label="$|y_g - y|$")
    for level, style in ((0.05, ":"), (0.01, "--")):
        ax_err.axhline(level, color="0.4", ls=style, lw=0.8, label=f"{level * 100:g} cm")
    ax_err.set_ylim(1e-5, max(1.0, float(np.nanmax(err)) * 2 if err.size else 1.0))
    ax_err.set_ylabel("|error| (m, log)")
    ax_err.set_title("b - tracking error")
    _legend_outside(ax_err)
    ax_err.grid(alpha=0.3, which="both")

    if np.isfinite(sig["saturated"]).any():
        # A strip above the signal, not a shade over it: a noisy run saturates in bursts.
        ax_b.fill_between(t, 1.12, 1.2, where=sig["saturated"] > 0.5, color="C3", alpha=0.6,
                          step="post", lw=0, label="saturated (strip)")
    _plot_u(ax_b, t, sig["u"], "C3", "control $u$")
    ax_b.set_ylim(-1.1, 1.22)
    ax_b.set_ylabel("control signal u (1)")
    ax_b.set_title("c - control signal")
    _legend_outside(ax_b)
    ax_b.grid(alpha=0.3)

    if has_int:
        ax_c = axes[3]
        ax_c.plot(t, sig["chi_i"], "C2", lw=1.3, label=r"$\chi_i$ (1), left axis")
        ax_c.set_ylabel(r"integrator $\chi_i$ (1)", color="C2")
        ax_c.tick_params(axis="y", colors="C2")
        ax_e = ax_c.twinx()
        ax_e.plot(t, sig["e_i"], "C1", lw=1.3, label="$e_i$ (m s), right axis")
        ax_e.set_ylabel("integrator $e_i$ (m s)", color="C1")
        ax_e.tick_params(axis="y", colors="C1")
        ax_c.set_title("d - integrator outputs")
        ax_c.grid(alpha=0.3)
        lines = [*ax_c.get_legend_handles_labels()[0], *ax_e.get_legend_handles_labels()[0]]
        ax_c.legend(lines, [h.get_label() for h in lines], loc="upper left",
                    bbox_to_anchor=(1.08, 1.0), borderaxespad=0.0, fontsize=8)
    for label, when in (events or {}).items():
        for ax in axes:
            ax.axvline(when, color="C5", lw=1.0, ls="-.")
        ax_a.annotate(f"{label} (t = {when:g} s)", (when, 1.0), xycoords=("data", "axes fraction"),
                      xytext=(3, -12), textcoords="offset points", fontsize=8, color="C5")
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_comparison(path: Path, title: str, task_trace: tuple[np.ndarray, np.ndarray],
                    traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
    """Position and control of several regulators on one scenario, overlaid.

    ``task_trace`` is ``(t, y_g)``; ``traces`` maps a legend label to ``(t, y, u)``.
    """
    plt = _pyplot()
    fig, (ax_y, ax_u) = plt.subplots(2, 1, figsize=(10.5, 7), sharex=True)
    ax_y.plot(*task_trace, "k--", lw=1.1, drawstyle="steps-post", label="task $y_g$")
    for i, (label, (t, y, u)) in enumerate(traces.items()):
        ax_y.plot(t, y, color=f"C{i}", lw=1.3, label=label)
        _plot_u(ax_u, t, u, f"C{i}", label, lw=1.0, raw=False)
    ax_y.set_ylabel("vertical position y (m, up)")
    ax_y.set_title("a - task and position")
    _legend_outside(ax_y)
    ax_y.grid(alpha=0.3)
    ax_u.set_ylabel("control signal u (1)")
    ax_u.set_xlabel("time t (s)")
    smoothed = any(chatters(t, u) for t, _, u in traces.values())
    ax_u.set_title("b - control signal" + (f" (a chattering u as its {SMOOTH_S:g} s moving mean; "
                                           "raw u in each run's own figure)" if smoothed else ""))
    ax_u.set_ylim(-1.1, 1.1)
    _legend_outside(ax_u)
    ax_u.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
