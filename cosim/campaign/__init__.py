"""Campaigns: Monte Carlo over the uncertain parameters, every run a full FMU
co-simulation through :mod:`cosim.master`, on Dask from one machine to a cluster.

``spec`` (what to run, ``--vary`` and TOML), ``sampling`` (scipy.stats.qmc designs),
``execution`` (Dask: tasks, workers, the FMUs as bytes), ``store`` (SQLite, one row per
run), ``report`` (distributions, P(spec), figures, sensitivity) and ``run`` (the whole
campaign, as ``python -m cosim campaign`` runs it). Needs ``dask[distributed]``.
"""
