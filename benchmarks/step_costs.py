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

from cosim.fmi.build import build_fmu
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
        for name, fmu, inputs in (("Regulator", reg_fmu, {"y_g": -9.99, "y": -10.0}),
                                  ("RovPlant", plant_fmu, {"u": -0.3})):
            with open_slave(fmu) as (s, vr):
                s.setReal([vr[k] for k in inputs], list(inputs.values()))
                clock = iter(range(10**9))  # each step starts where the last ended

                def fmu_step(n, s=s, clock=clock):
                    for _ in range(n):
                        s.doStep(next(clock) * 0.001, 0.001)
                rows.append((f"{name}.fmu doStep via fmpy FMU2Slave", _median_us(fmu_step, n)))
    # The adapters' table-based get/set (what pythonfmu's path of the shim calls) against
    # pythonfmu's generic ones, on one slave.
    from pythonfmu import Fmi2Slave

    from regulator.slave_regulator import Regulator

    slave = Regulator(instance_name="bench", resources=".")
    out_vrs = [v.value_reference for v in slave.vars.values() if v.name in ("u", "u_hat", "e_i", "chi_i")]
    in_vrs = [v.value_reference for v in slave.vars.values() if v.name in ("y_g", "y")]
    slave._initialized = True
    generic_get = lambda n: [Fmi2Slave.get_real(slave, out_vrs) for _ in range(n)]  # noqa: E731
    fast_get = lambda n: [slave.get_real(out_vrs) for _ in range(n)]  # noqa: E731
    generic_set = lambda n: [Fmi2Slave.set_real(slave, in_vrs, [-9.99, -10.0]) for _ in range(n)]  # noqa: E731
    fast_set = lambda n: [slave.set_real(in_vrs, [-9.99, -10.0]) for _ in range(n)]  # noqa: E731
    rows += [("slave get_real(4 outputs): pythonfmu generic", _median_us(generic_get, n)),
             ("slave get_real(4 outputs): our tables", _median_us(fast_get, n)),
             ("slave set_real(2 inputs): pythonfmu generic (no refresh)", _median_us(generic_set, n)),
             ("slave set_real(2 inputs): ours (with output refresh)", _median_us(fast_set, n))]
    for name, us in rows:
        print(f"{name:<58} {us:8.2f} us/call")


if __name__ == "__main__":
    main()
