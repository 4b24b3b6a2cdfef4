"""Per-step cost of the plain models and of one FMU doStep through fmpy.

    python benchmarks/step_costs.py [--steps N]

Prints microseconds per step, median of 5 repetitions, all measured in this one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from fmpy_driver import open_slave

from cosim.build import build_fmu
from plant.rov import RovModel
from regulator.law import LfmRegulator


def _median_us(fn, n: int, reps: int = 5) -> float:
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn(n)
        times.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=20000)
    n = ap.parse_args().steps

    law = LfmRegulator()

    def plain_law(n):
        for k in range(n):
            law.step(-10.0 + 0.001 * (k % 7), -10.0)

    model = RovModel()
    model.set_input(-0.3)

    def plain_plant(n):
        for k in range(n):
            model.advance(k * 0.001, 0.001)

    rows = [("plain law step (LfmRegulator.step)", _median_us(plain_law, n)),
            ("plain plant step (RovModel.advance, 1 ms RK4)", _median_us(plain_plant, n))]
    with tempfile.TemporaryDirectory() as d:
        reg_fmu, plant_fmu = build_fmu("Regulator", Path(d)), build_fmu("RovPlant", Path(d))
        with open_slave(reg_fmu) as (s, vr):
            s.setReal([vr["y_g"], vr["y"]], [-9.99, -10.0])

            def fmu_reg(n):
                for k in range(n):
                    s.doStep(k * 0.001, 0.001)
            rows.append(("Regulator.fmu doStep via fmpy FMU2Slave", _median_us(fmu_reg, n)))
        with open_slave(plant_fmu) as (s, vr):
            s.setReal([vr["u"]], [-0.3])

            def fmu_plant(n):
                for k in range(n):
                    s.doStep(k * 0.001, 0.001)
            rows.append(("RovPlant.fmu doStep via fmpy FMU2Slave", _median_us(fmu_plant, n)))
    for name, us in rows:
        print(f"{name:<50} {us:8.2f} us/step")


if __name__ == "__main__":
    main()
