"""The co-simulation master: one closed-loop run of a regulator FMU and a plant FMU.

:mod:`cosim.master.run` checks and sets up a run and collects its results;
:mod:`cosim.master.loop` steps the FMUs, in the C loop of ``steploop.c``
(:mod:`cosim.master.native` compiles and loads it).
"""

from cosim.master.run import PLANT_PORTS, REGULATOR_PORTS, RunPlan, check_run, run_cosimulation

__all__ = ["PLANT_PORTS", "REGULATOR_PORTS", "RunPlan", "check_run", "run_cosimulation"]
