"""Throughput of campaigns on this machine: one worker against two, the campaign's own
overhead, and the fixed cost of a run on a warm worker (docs/campaigns.md).

Run from the repository root, on a quiet machine: ``python benchmarks/campaign_throughput.py``
(about 3 minutes). Campaigns of the step task through the real FMUs, one regulator,
varied payload (no new tether table after each worker's first run):

1. 16 runs of 100 s (the study's length) on 1 worker, 2. the same on 2 workers:
   throughput ratio (each worker's first run also builds the tether table, about 3.5 s,
   a cost a longer campaign spreads thinner);
3. overhead: 1 - (sum of the runs' wall times on their workers) / (workers x wall time);
4. fixed cost: the runs' wall times against their steps, 5 s and 20 s runs on warm
   workers, a straight line through them; its intercept is the cost a run has whatever
   its length (instances reset, parameters set, the scheduling and the row).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from cosim.campaign.run import prepare, run_campaign
from cosim.campaign.spec import CampaignSpec, parse_vary
from cosim.fmi.build import build_all

FMUS = Path("fmus")


def campaign(samples: int, duration: float, workers: int,
             out: Path) -> tuple[float, list[dict], float]:
    spec = CampaignSpec(controllers=("lfm",), vary=(parse_vary("plant.m_payload=uniform:0:60"),),
                        samples=samples, duration=duration, seed=1)
    rows: list[dict] = []
    prepared = prepare(spec, FMUS)
    t0 = time.perf_counter()
    outcome = run_campaign(prepared, out, workers=workers, on_row=rows.append)
    wall = time.perf_counter() - t0
    assert outcome.failed == 0, outcome
    return outcome.execution["wall_s"], rows, wall


def main() -> None:
    build_all(FMUS)
    with tempfile.TemporaryDirectory(prefix="campaign_bench_") as tmp:
        tmp = Path(tmp)
        w1, rows1, all1 = campaign(16, 100.0, 1, tmp / "one")
        w2, rows2, all2 = campaign(16, 100.0, 2, tmp / "two")
        _, long_, _ = campaign(24, 20.0, 2, tmp / "long")
        _, short, _ = campaign(24, 5.0, 2, tmp / "short")
    runs1 = sum(r["wall_time_s"] for r in rows1)
    runs2 = sum(r["wall_time_s"] for r in rows2)
    print(f"16 runs of 100 s: 1 worker {w1:.1f} s, 2 workers {w2:.1f} s: throughput "
          f"x{w1 / w2:.2f}")
    print(f"  (whole campaign with cluster start and report: {all1:.1f} s and {all2:.1f} s)")
    print(f"overhead, 1 worker: {100 * (1 - runs1 / w1):.1f} %; 2 workers: "
          f"{100 * (1 - runs2 / (2 * w2)):.1f} %")
    # Warm runs only: each worker's first run pays the extraction and the tether table.
    warm_long = sorted(r["wall_time_s"] for r in long_)[: len(long_) - 2]
    warm_short = sorted(r["wall_time_s"] for r in short)[: len(short) - 2]
    a, b = statistics.median(warm_short), statistics.median(warm_long)
    per_step = (b - a) / 15_000
    fixed = a - 5_000 * per_step
    print(f"warm run: 5 s {a:.3f} s, 20 s {b:.3f} s median -> {per_step * 1e6:.1f} us/step, "
          f"fixed cost {fixed * 1e3:.0f} ms a run")
    run_100 = fixed + 100_000 * per_step
    print(f"a 100 s run: {run_100:.2f} s; 1,000 of them: {1000 * run_100 / 2 / 60:.1f} min on "
          f"this 2-core machine, {1000 * run_100 / 64 / 60:.1f} min on 64 cores")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
