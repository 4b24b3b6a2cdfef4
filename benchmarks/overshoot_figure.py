"""Figure of docs/overshoot.md: the paper's law and exit prediction on step and payload.

``python benchmarks/overshoot_figure.py [--out DIR | --docs]`` (about a minute; plain
models, which equal the FMUs to 1e-12, see tests/test_baselines_fmu.py): writes
``DIR/overshoot.png`` (default ``results/figures``), or with ``--docs`` the tracked
``docs/figures/overshoot.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from cosim.metrics import compute_metrics
from cosim.plainloop import run_plain
from cosim.study.scenarios import SCENARIOS

DOCS = Path(__file__).resolve().parent.parent / "docs" / "figures"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, default=Path("results") / "figures",
                       help="output folder (default: results/figures)")
    where.add_argument("--docs", action="store_true",
                       help="write docs/figures/overshoot.png instead")
    args = ap.parse_args()
    out = (DOCS if args.docs else args.out) / "overshoot.png"
    fig, axes = plt.subplots(3, 2, figsize=(11, 9), sharex="col")
    for col, (name, window) in enumerate((("step", (0.0, 25.0)), ("payload", (50.0, 75.0)))):
        sc = SCENARIOS[name]
        summary = []
        for on, style in ((False, "C3"), (True, "C0")):
            controller = "lfm-exit" if on else "lfm"  # the criterion's gains, as run runs
            r = run_plain(sc.run(controller).config, controller)
            m = compute_metrics(r)
            label = "exit prediction" if on else "paper law"
            settling = ("never" if m.settling_time_s is None
                        else f"{m.settling_time_s:.1f} s")
            summary.append(f"{label}: overshoot {m.overshoot_m:.3f} m, settling {settling}")
            # Half-open window: the sample at the next switching instant (sign(0) = 0 in
            # eq. 22) belongs to the next segment and would draw a spike.
            sel = (r.time >= window[0]) & (r.time < window[1])
            t = r.time[sel]
            if not on:
                axes[0, col].plot(t, r["y_g"][sel], "k--", lw=1, drawstyle="steps-post",
                                  label="task $y_g$")
            axes[0, col].plot(t, r["y"][sel], style, lw=1.4, label=label)
            axes[1, col].plot(t, r["u"][sel], style, lw=1.1)
            axes[2, col].plot(t, r["e_i"][sel], style, lw=1.1)
        axes[0, col].set_title(f"{name}, t = {window[0]:g}-{window[1]:g} s\n"
                               + "\n".join(summary), fontsize=9)
        axes[2, col].set_xlabel("time t (s)")
    axes[0, 0].set_ylabel("y (m, up)")
    axes[1, 0].set_ylabel("u (1)")
    axes[2, 0].set_ylabel("$e_i$ (m s)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=3, fontsize=9, frameon=False)
    fig.suptitle(f"payload: {SCENARIOS['payload'].description}", y=0.955, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    print(out)


if __name__ == "__main__":
    main()
