"""A batch of trials — the study's, a sweep's — run as tasks (``workers.run_tasks``), each
result written as it arrives (``results.ResultsTable``), the trials already done skipped.

A job carries its trial's whole scenario as YAML (the participant's draws and its own seed
already applied), so a worker needs nothing else and the job's key is the trial's identity.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ortho_drake.analysis.metrics import trial_metrics
from ortho_drake.builders.trial import run_trial
from ortho_drake.config.resources import project_version
from ortho_drake.config.scenario import Scenario, dump_scenario, load_scenario
from ortho_drake.study.progress import bar
from ortho_drake.study.results import ResultsTable, trial_key
from ortho_drake.study.workers import run_tasks, scheduler_address


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a batch; the message says how many trials are kept where."""


@dataclass(frozen=True)
class TrialJob:
    """One trial: ``labels`` (varied fields, participant, setting, order: the row's leading
    columns), the scenario it runs, where its logs go (relative to the output folder)."""

    labels: tuple[tuple[str, object], ...]
    text: str
    log: str

    @property
    def key(self) -> str:
        return trial_key(self.text)

    @staticmethod
    def of(labels: dict, scenario: Scenario, log: str) -> TrialJob:
        return TrialJob(tuple(labels.items()), dump_scenario(scenario), log)


@dataclass
class Batch:
    """The batch's rows in job order, and how many trials ran now / were found done."""

    rows: list[dict]
    ran: int
    skipped: int


def run_job(job: TrialJob) -> tuple[dict, dict[str, np.ndarray]]:
    """Worker: simulates the trial; returns its row and its logs (the caller writes both, so
    workers need no shared file system)."""
    scenario = load_scenario(scenario_text=job.text)
    start = time.perf_counter()
    logs, _ = run_trial(scenario)
    wall = time.perf_counter() - start
    row = {"key": job.key, "version": project_version(), **dict(job.labels),
           "seed": scenario.seed}
    row.update(trial_metrics(logs))
    row.update(sim_time_s=float(logs["t"][-1]), wall_s=wall, log=job.log)
    return row, logs


def run_batch(jobs: list[TrialJob], out_dir: Path, base: Scenario, workers: int | None = None,
              scheduler: str | None = None, progress: bool = False, fresh: bool = False,
              name: str = "trials") -> Batch:
    """Runs the jobs not yet in ``out_dir``'s table (all of them with ``fresh``) as tasks,
    writing each result as it arrives; returns every job's row, in job order."""
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("two jobs of the batch are the same trial")
    table = ResultsTable(out_dir, dump_scenario(base), fresh)
    for loss in table.dropped:
        print(f"ortho-drake: warning: --out {str(out_dir)!r}: {loss}: dropped, its trial runs "
              "again", file=sys.stderr)
    todo = [job for job in jobs if not table.done(job.key)]
    address = scheduler_address(scheduler)
    count = workers or os.cpu_count() or 1
    where = address or f"{min(count, max(len(todo), 1))} workers"
    with bar(len(jobs), f"{name} ({where})", "trials", progress) as shown:
        shown.update(len(jobs) - len(todo))
        try:
            for row, logs in run_tasks(run_job, todo, workers, address):
                table.add(row, logs)
                shown.update(1)
        except KeyboardInterrupt:
            kept = sum(map(table.done, keys))
            raise Interrupted(f"interrupted; {kept} of {len(jobs)} trials kept in {out_dir}; "
                              "rerun the same command to resume") from None
    rows = [table.rows[key] for key in keys]
    table.rewrite(rows)
    return Batch(rows, ran=len(todo), skipped=len(jobs) - len(todo))
