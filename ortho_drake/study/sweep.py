"""Parameter sweeps: the study repeated at every point of a grid (or list) of scenario overrides,
to see how the result depends on the attention model, the impedance or the protocol.

A spec is YAML (a file, and/or ``--vary field=v1,v2,...`` on the command line)::

    grid:                      # every combination of these values
      attention.alpha0: [0.05, 0.1, 0.2]
      attention.T: [1.0, 2.0, 4.0]
    points:                    # and/or explicit points (crossed with the grid)
      - {haptic.k_z_max: 400.0, haptic.D: 10.0}
    participants: 6            # per point (default 3)
    settings: [shared]         # default: all three

Each field is a dotted scenario field; every point's scenario, and every trial's, is checked
before anything runs (unknown field, wrong type, out of range: the scenario's own messages,
with the point). The participants' drawn fields (``population.DRAWN``) cannot be varied — vary
their population spread instead — nor can ``setting`` (use ``settings``), ``seed`` (every
participant has its own) or the hardware (a sweep is simulated).

Trials run like the study's (``batch.run_batch``): Dask tasks, results written to
``trials.csv`` as each finishes with every varied field as a column, logs in
``trials/<key>.npz``, a rerun skipping what is done. ``sweep_summary.json`` holds per point and
setting each metric's mean with a bootstrap 95 % interval, and the paired comparisons of shared
control against the other settings run; ``fig_sweep_<field>.png`` plots each metric against
each varied field.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ortho_drake.analysis.metrics import METRICS
from ortho_drake.analysis.statistics import holm, mean_interval, paired_comparison
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.config.scenario import Scenario, ScenarioError, UniqueKeyLoader, with_overrides
from ortho_drake.study.batch import Batch, TrialJob, run_batch
from ortho_drake.study.population import DRAWN, SETTINGS
from ortho_drake.study.study import StudyError, check_output, json_safe, study_jobs

SPEC_KEYS = ("grid", "points", "participants", "settings")


class SweepError(StudyError):
    """A sweep spec is malformed; the message names the key or field and the rule."""


@dataclass
class SweepSpec:
    """The points (each a mapping of dotted field -> value, all with the same fields), the
    participants per point and the settings."""

    fields: tuple[str, ...]
    points: list[dict[str, Any]]
    participants: int = 3
    settings: tuple[str, ...] = SETTINGS


def parse_vary(text: str) -> tuple[str, list]:
    """``"field=v1,v2,..."`` -> (field, [v1, v2, ...]); each value is read as YAML."""
    field, sep, values = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise SweepError(f"--vary {text!r}: expected FIELD=V1,V2,..., e.g. "
                         "attention.alpha0=0.1,0.2")
    items = [v.strip() for v in values.split(",")]
    if not any(items) or "" in items:
        raise SweepError(f"--vary {text!r}: an empty value; give FIELD=V1,V2,...")
    try:
        return field, [yaml.safe_load(v) for v in items]
    except yaml.YAMLError as e:
        raise SweepError(f"--vary {text!r}: a value is not YAML ({e})") from None


def _check_field(field: str, where: str) -> None:
    if not isinstance(field, str) or not field:
        raise SweepError(f"{where}: field {field!r} is not a dotted scenario field name")
    if field in DRAWN:
        raise SweepError(f"{where}: {field} is drawn for each participant from "
                         f"population.{field.split('.')[1]}; vary its mean or sd instead "
                         f"(e.g. population.{field.split('.')[1]}.mean)")
    if field == "setting":
        raise SweepError(f"{where}: setting is not a field to vary; give settings: [...] "
                         "(or --settings)")
    if field == "seed":
        raise SweepError(f"{where}: seed: every participant's trials have their own seeds "
                         "drawn from it; run more participants (-n) instead")
    if field.split(".")[0] == "hardware":
        raise SweepError(f"{where}: {field}: a sweep runs simulated trials; the hardware "
                         "section cannot be varied")


def _values(field: str, values: Any, where: str) -> list:
    if not isinstance(values, list) or not values:
        raise SweepError(f"{where}.{field} = {values!r}: expected a non-empty list of values")
    for i, v in enumerate(values):
        if v in values[:i]:
            raise SweepError(f"{where}.{field}: value {v!r} is listed twice")
    return values


def load_spec(path: str | Path | None = None, vary: list[str] = (),
              participants: int | None = None, settings: tuple[str, ...] | None = None
              ) -> SweepSpec:
    """The spec from ``path`` (YAML) and the ``--vary`` items (added to its grid);
    ``participants`` and ``settings`` override the file's. Checks its shape (not yet the
    scenarios: :func:`sweep_jobs` does)."""
    where = "sweep spec"
    raw: dict = {}
    if path is not None:
        where = f"sweep spec {str(path)!r}"
        try:
            text = Path(path).read_text()
        except OSError as e:
            raise SweepError(f"{where}: cannot read it ({e.strerror or e})") from None
        except UnicodeDecodeError as e:
            raise SweepError(f"{where}: not a text (YAML) file (byte {e.start} is not "
                             "UTF-8)") from None
        try:
            raw = yaml.load(text, Loader=UniqueKeyLoader) or {}  # safe; refuses repeated keys
        except yaml.YAMLError as e:
            raise SweepError(f"{where}: YAML syntax error: {e}") from None
        if not isinstance(raw, dict):
            raise SweepError(f"{where}: expected a mapping with keys {list(SPEC_KEYS)}")
        for key in raw:
            if key not in SPEC_KEYS:
                raise SweepError(f"{where}: unknown key {key!r} (known: {list(SPEC_KEYS)})")
    grid = raw.get("grid") or {}
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid = {grid!r}: expected a mapping of field: [values]")
    grid = {f: _values(f, v, f"{where}: grid") for f, v in grid.items()}
    origin = dict.fromkeys(grid, f"{where}'s grid")
    for item in vary:
        field, values = parse_vary(item)
        if field in grid:
            raise SweepError(f"--vary {item!r}: {field} is varied twice (also in "
                             f"{origin[field]})")
        grid[field] = _values(field, values, "--vary")
        origin[field] = f"--vary {item!r}"
    listed = raw.get("points") or []
    if not isinstance(listed, list) or not all(isinstance(p, dict) and p for p in listed):
        raise SweepError(f"{where}: points = {listed!r}: expected a list of non-empty mappings "
                         "of field: value")
    for i, p in enumerate(listed[1:], 1):
        if sorted(p) != sorted(listed[0]):
            raise SweepError(f"{where}: points[{i}] sets {sorted(p)}, points[0] "
                             f"{sorted(listed[0])}: every point sets the same fields")
    point_fields = list(listed[0]) if listed else []
    for field in point_fields:
        if field in grid:
            raise SweepError(f"{where}: {field} is both in points and in the grid")
    fields = tuple(point_fields) + tuple(grid)
    if not fields:
        raise SweepError(f"{where}: nothing to vary; give grid:, points: or --vary FIELD=V1,V2")
    for field in fields:
        _check_field(field, where)
    combos = [dict(zip(grid, values, strict=True))
              for values in itertools.product(*grid.values())]
    points = [{**p, **c} for p in (listed or [{}]) for c in combos]
    n = participants if participants is not None else raw.get("participants", 3)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError(f"{where}: participants = {n!r}: must be an integer >= 1")
    chosen = settings if settings is not None else raw.get("settings", list(SETTINGS))
    if isinstance(chosen, str) or not isinstance(chosen, list | tuple) or not chosen:
        raise SweepError(f"{where}: settings = {chosen!r}: expected a list, some of {SETTINGS}")
    for s in chosen:
        if s not in SETTINGS:
            raise SweepError(f"{where}: settings: {s!r} is not one of {SETTINGS}")
    return SweepSpec(fields, points, n, tuple(s for s in SETTINGS if s in chosen))


def describe(point: dict[str, Any]) -> str:
    return ", ".join(f"{f} = {v!r}" for f, v in point.items())


def sweep_jobs(base: Scenario, spec: SweepSpec) -> list[TrialJob]:
    """Every trial of the sweep, each point's scenario and trials validated first."""
    if base.hardware.any_real():
        raise SweepError("the scenario's hardware section names real devices: a sweep runs "
                         "simulated trials only")
    jobs = []
    for j, point in enumerate(spec.points):
        try:
            scenario = preflight(with_overrides(base, point))
            point_jobs = study_jobs(scenario, spec.participants, settings=spec.settings)
        except ScenarioError as e:
            raise ScenarioError(f"sweep point {j} ({describe(point)}): {e}") from None
        for job in point_jobs:
            labels = {**point, **dict(job.labels)}
            jobs.append(TrialJob(tuple(labels.items()), job.text,
                                 f"trials/{job.key[:16]}.npz"))
    return jobs


def run_sweep(base: Scenario, spec: SweepSpec, out_dir: Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = False,
              fresh: bool = False) -> tuple[dict, Batch]:
    """Runs the sweep (the trials not yet in ``out_dir``), writes the table, the summary and
    the figures; returns the summary and the batch."""
    jobs = sweep_jobs(base, spec)
    out_dir = Path(out_dir)
    check_output(out_dir)
    batch = run_batch(jobs, out_dir, base, workers, scheduler, progress, fresh, "sweep")
    summary = summarize_sweep(batch.rows, spec)
    (out_dir / "sweep_summary.json").write_text(
        json.dumps(json_safe(summary), indent=2, allow_nan=False) + "\n")
    from ortho_drake.analysis.plots import sweep_figure  # matplotlib: only to draw

    for field in spec.fields:
        sweep_figure(summary, field, out_dir / f"fig_sweep_{field}.png")
    return summary, batch


def summarize_sweep(rows: list[dict], spec: SweepSpec) -> dict:
    """Per point and setting, each metric's mean, SD and bootstrap 95 % interval of the mean
    over the participants; per point, the paired comparisons of shared control with each
    other setting run (Wilcoxon p, Holm across the metrics, rank-biserial r, median
    interval)."""
    points = []
    for point in spec.points:
        here = [r for r in rows if all(r[f] == v for f, v in point.items())]
        entry: dict = {"point": point, "settings": {}, "shared_minus": {}}
        by = {(r["participant"], r["setting"]): r for r in here}
        participants = sorted({r["participant"] for r in here})
        for setting in spec.settings:
            entry["settings"][setting] = {
                m: mean_interval(np.array([by[p, setting][m] for p in participants]))
                for m in METRICS}
        if "shared" in spec.settings:
            for other in (s for s in spec.settings if s != "shared"):
                comparison = {m: paired_comparison(np.array(
                    [by[p, "shared"][m] - by[p, other][m] for p in participants]))
                    for m in METRICS}
                adjusted = holm([comparison[m]["wilcoxon_p"] for m in METRICS])
                for m, p_holm in zip(METRICS, adjusted, strict=True):
                    comparison[m]["holm_p"] = p_holm
                entry["shared_minus"][other] = comparison
        points.append(entry)
    return {"fields": list(spec.fields), "participants": spec.participants,
            "settings": list(spec.settings), "points": points}


def format_sweep(summary: dict) -> str:
    """Per metric, a row per point: each setting's mean [95 % interval]."""
    from ortho_drake.analysis.plots import METRIC_PANELS  # matplotlib: only to draw

    fields, settings = summary["fields"], summary["settings"]
    width = max(12, *(len(f) + 2 for f in fields))
    lines = []
    for metric, scale, label in METRIC_PANELS:
        lines.append(label)
        lines.append("".join(f"{f:>{width}s}" for f in fields)
                     + "".join(f"{s:>28s}" for s in settings))
        for entry in summary["points"]:
            cells = [f"{entry['point'][f]!s:>{width}s}" for f in fields]
            for s in settings:
                e = entry["settings"][s][metric]
                lo, hi = (x * scale for x in e["mean_ci95"])
                cells.append(f"{e['mean'] * scale:>10.3g} [{lo:.3g}, {hi:.3g}]".rjust(28))
            lines.append("".join(cells))
        lines.append("")
    lines.append(f"(mean [bootstrap 95 % interval of the mean] over {summary['participants']} "
                 "participants per point)")
    return "\n".join(lines)
