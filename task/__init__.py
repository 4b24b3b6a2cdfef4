"""The task signals of the paper's experiments, eqs. (22) and (23): a plain model
(:mod:`task.signals`) and its pythonfmu adapter (``task/slave_task.py``, ``Task.fmu``)."""

from task.signals import TASK_KINDS, Task

__all__ = ["TASK_KINDS", "Task"]
