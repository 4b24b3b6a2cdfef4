"""Figures in the layout of the paper's Figures 2 and 3."""

from __future__ import annotations

from pathlib import Path

from cosim.results import SimulationResult

__all__ = ["plot_run"]


def plot_run(result: SimulationResult, path: Path, title: str) -> None:
    """Panel a: task and depth; panel b: control signal and integrator outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.time
    fig, (ax_a, ax_b) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ax_a.plot(t, result["y_g"], "k--", lw=1.2, label="task $y_g$")
    ax_a.plot(t, result["y"], "C0", lw=1.5, label="position $y$")
    ax_a.set_ylabel("vertical position y (m, up)")
    ax_a.set_title("a - given and actual values of the controlled variable")
    ax_a.legend(loc="best")
    ax_a.grid(alpha=0.3)
    ax_b.plot(t, result["u"], "C3", lw=1.4, label="control $u$ (1)")
    ax_b.fill_between(t, -1.05, 1.05, where=result["saturated"] > 0.5, color="C3", alpha=0.12,
                      step="post", label="saturated")
    ax_b.set_ylim(-1.1, 1.1)
    ax_b.set_xlabel("time t (s)")
    ax_b.set_ylabel("control signal u (1)")
    ax_b.set_title("b - control signal and integrator outputs")
    ax_b.grid(alpha=0.3)
    # The integrators reach tens of units while u stays in [-1, 1]: own axis.
    ax_i = ax_b.twinx()
    ax_i.plot(t, result["chi_i"], "C2", lw=1.2, label=r"integrator $\chi_i$ (1)")
    ax_i.plot(t, result["e_i"], "C1", lw=1.2, label="integrator $e_i$ (m s)")
    ax_i.set_ylabel(r"$\chi_i$ (1), $e_i$ (m s)")
    lines = ax_b.get_legend_handles_labels()
    more = ax_i.get_legend_handles_labels()
    ax_b.legend(lines[0] + more[0], lines[1] + more[1], loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
