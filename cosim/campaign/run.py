"""A whole campaign: check everything, hold the output folder, run what is not done yet,
export and report.

Everything that can be checked is checked before any run: the specification, every
varied name against the FMUs' parameters (listing the valid ones), every range against
the declared one, one configuration of every scenario and regulator through the
master's own checks, the output folder (held by flock: a second campaign into it is
refused) and the results file (damaged, or another campaign's: refused).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim import stopping
from cosim.campaign.execution import FmuBlob, connect, make_tasks, run_config, run_tasks
from cosim.campaign.report import write_report
from cosim.campaign.sampling import samples
from cosim.campaign.spec import CampaignSpec, check_against, content_hash
from cosim.campaign.store import ResultStore
from cosim.outputs import OutputFolder

__all__ = ["DB_NAME", "CampaignOutcome", "PreparedCampaign", "prepare", "report_only",
           "rows_of", "run_campaign"]

DB_NAME = "results.sqlite"


@dataclass(frozen=True)
class CampaignOutcome:
    """What a campaign did.

    Attributes
    ----------
    campaign_id : str
        Content hash of the specification and the FMUs.
    total, skipped, ran, failed : int
        Runs of the campaign, already in the results file, run now, failed among those.
    execution : dict
        What the execution measured (workers, wall time, worker deaths), empty if
        nothing ran.
    summary : dict
        The report's numbers.
    """

    campaign_id: str
    total: int
    skipped: int
    ran: int
    failed: int
    execution: dict[str, Any]
    summary: dict[str, Any]


@dataclass(frozen=True)
class PreparedCampaign:
    """A campaign checked against its FMUs, ready to run.

    Attributes
    ----------
    spec : CampaignSpec
        What to run.
    campaign_id : str
        Content hash of the specification and the FMUs' GUIDs.
    fmus, guids : dict
        FMU name (the regulators' and ``"RovPlant"``) -> file, and -> GUID.
    warnings : list of str
        What the checks found that does not stop the campaign.
    """

    spec: CampaignSpec
    campaign_id: str
    fmus: dict[str, Path]
    guids: dict[str, str]
    warnings: list[str]


def prepare(spec: CampaignSpec, fmu_dir: Path) -> PreparedCampaign:
    """Check the campaign against its FMUs; raises ConfigError or FmuError."""
    from cosim.fmi.instance import describe
    from cosim.master import check_run
    from cosim.regulators import REGULATORS

    spec.validate()
    fmus = {REGULATORS[c].fmu: Path(fmu_dir) / f"{REGULATORS[c].fmu}.fmu"
            for c in spec.controllers}
    fmus["RovPlant"] = Path(fmu_dir) / "RovPlant.fmu"
    mds = {name: describe(path) for name, path in fmus.items()}

    def params(md):
        return {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    warnings: list[str] = []
    for c in spec.controllers:
        for w in check_against(spec, {"plant": params(mds["RovPlant"]),
                                      "regulator": params(mds[REGULATORS[c].fmu])}):
            if w not in warnings:
                warnings.append(w)
    _check_criterion(spec)
    # The medians: a normal that can leave its parameter's range is only a warning.
    middle = {d.target: float(d.value(0.5)) for d in spec.vary}
    middle |= {d.target: d.factor * middle[d.source] for d in spec.derive}
    for task in make_tasks(spec, [middle], {}):
        check_run(fmus[REGULATORS[task.controller].fmu], fmus["RovPlant"], run_config(task))
        for w in _inert(spec, run_config(task), task.scenario, params(mds["RovPlant"])):
            if w not in warnings:
                warnings.append(w)
    guids = {n: md.guid for n, md in sorted(mds.items())}
    key = {"spec": spec.campaign_id, "fmus": guids}
    cid = content_hash(key)
    return PreparedCampaign(spec, cid, fmus, guids, warnings)


def _inert(spec: CampaignSpec, config, scenario: str, plant_vars: dict) -> list[str]:
    """Warnings for varied parameters that cannot act within a scenario's runs: their
    switching time at or after the run's end (the rank correlations then rank noise)."""
    from plant.rov import SWITCHED

    targets = {d.target for d in spec.vary} | {d.target for d in spec.derive}
    out = []
    for switch, acting in SWITCHED.items():
        if f"plant.{switch}" in targets:
            continue
        t = float(config.plant_parameters.get(switch, plant_vars[switch].start))
        for name in acting:
            if f"plant.{name}" in targets and t >= config.duration:
                out.append(f"plant.{name} acts from plant.{switch} = {t:g} s, not within "
                           f"scenario {scenario}'s {config.duration:g} s runs: it cannot "
                           f"change them (lengthen the runs or vary plant.{switch})")
    return out


def _check_criterion(spec: CampaignSpec) -> None:
    """A varied ``regulator.k`` must lie inside criterion (13)'s range for the nominal
    plant of every scenario (its preset), unless the spec allows it: ConfigError naming
    the value and the range."""
    from cosim.errors import ConfigError
    from cosim.gains import gains_for
    from cosim.study.scenarios import SCENARIOS
    from plant.presets import preset

    varied = [d for d in spec.vary if d.target == "regulator.k"]
    if not varied or spec.allow_outside_criterion:
        return
    lo, hi = varied[0].support()
    for name in spec.scenarios:
        tuning = gains_for("criterion", preset(spec.plant_preset or SCENARIOS[name].preset)).tuning
        k_min, k_max = tuning.k_min, tuning.k_max
        if not (k_min * (1 - 1e-9) <= lo and hi <= k_max * (1 + 1e-9)):
            bad = lo if lo < k_min else hi
            raise ConfigError(
                f"--vary {varied[0].text()}: regulator.k = {bad:g} 1/m is outside criterion "
                f"(13)'s range for scenario {name}'s plant, [{k_min:.4g}, {k_max:.4g}] 1/m; "
                "set allow_outside_criterion = true to run it anyway")


def _spec_record(p: PreparedCampaign) -> dict:
    return p.spec.as_dict() | {"campaign_id": p.campaign_id}


def run_campaign(prepared: PreparedCampaign, out: Path, *, workers: int | None = None,
                 scheduler: str | None = None, connect_timeout_s: float = 20.0,
                 on_start: Callable[[int, int], None] = lambda todo, skipped: None,
                 on_row: Callable[[dict], None] = lambda row: None,
                 on_phase: Callable[[str], None] = lambda text: None) -> CampaignOutcome:
    """Run the campaign into ``out`` (``results.sqlite``, ``runs.csv``, the report).

    Completed and failed runs already in the results file are not run again; a stop
    signal ends it after the rows that arrived (those in flight are lost).
    ``on_start(todo, skipped)`` is called once the results file is open, ``on_row(row)``
    for each run as it finishes, ``on_phase(text)`` when a slow step without runs begins
    (connecting, starting the workers, writing the report). ``connect_timeout_s`` (s)
    bounds the wait for ``scheduler``.
    """
    spec = prepared.spec
    tasks = make_tasks(spec, samples(spec), prepared.guids)
    with ExitStack() as stack:
        # The scheduler answers before anything is written.
        client = None
        if scheduler is not None:
            on_phase(f"connecting to the Dask scheduler at {scheduler}")
            client = stack.enter_context(connect(scheduler, connect_timeout_s))
        folder = stack.enter_context(OutputFolder(out))
        store = stack.enter_context(ResultStore(folder.path / DB_NAME, prepared.campaign_id,
                                                _spec_record(prepared), spec.columns))
        done = store.done()
        todo = [t for t in tasks if t.run_id not in done]
        on_start(len(todo), len(tasks) - len(todo))
        failed = 0
        execution: dict[str, Any] = {}
        if todo:
            from cosim.regulators import REGULATORS

            blobs = {REGULATORS[c].fmu: FmuBlob.read(prepared.fmus[REGULATORS[c].fmu])
                     for c in spec.controllers}

            def arrived(task, row):
                nonlocal failed
                store.add(row | {"campaign_id": prepared.campaign_id})
                failed += row["status"] != "completed"
                on_row(row)
            if client is None:
                on_phase(f"starting {workers or os.cpu_count() or 1} local Dask workers")
            execution = run_tasks(todo, blobs, FmuBlob.read(prepared.fmus["RovPlant"]), arrived,
                                  workers=workers, client=client,
                                  should_stop=lambda: stopping.received() is not None)
        on_phase("writing runs.csv and the report (tables, figures)")
        summary = _export_and_report(folder, store, prepared)
    return CampaignOutcome(prepared.campaign_id, len(tasks), len(tasks) - len(todo),
                           execution.get("rows", 0), failed, execution, summary)


def _export_and_report(folder: OutputFolder, store: ResultStore, prepared: PreparedCampaign) -> dict:
    store.export_csv(folder.stage("runs.csv"))
    store.export_parquet(folder.stage("runs.parquet"))
    folder.commit("runs")
    summary = write_report(store.rows(), _spec_record(prepared), prepared.spec.columns,
                           folder.stage, tuple(prepared.warnings))
    folder.commit("report")
    return summary


def report_only(prepared: PreparedCampaign, out: Path) -> dict:
    """Write the report of the campaign in ``out`` from its results file; run nothing."""
    from cosim.errors import ConfigError

    db = Path(out) / DB_NAME
    if not db.is_file():
        raise ConfigError(f"--report: {db} does not exist; run the campaign first")
    with OutputFolder(out) as folder, ResultStore(db, prepared.campaign_id,
                                                  _spec_record(prepared),
                                                  prepared.spec.columns) as store:
        return _export_and_report(folder, store, prepared)


def rows_of(prepared: PreparedCampaign, out: Path) -> list[dict[str, Any]]:
    """Every row of the campaign's results file in ``out`` (ConfigError if it has none,
    or it is another campaign's)."""
    from cosim.errors import ConfigError

    db = Path(out) / DB_NAME
    if not db.is_file():
        raise ConfigError(f"{db} does not exist; run the campaign first")
    with ResultStore(db, prepared.campaign_id, _spec_record(prepared),
                     prepared.spec.columns) as store:
        return store.rows()
