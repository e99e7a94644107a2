"""The user study in simulation (paper Sec. IV): P virtual participants x 3 settings.

Each participant (``population.participant``) does full robot control (w = 1), full human
control (w = 0) and attention-based shared control in a randomized, seeded order, drilling the
30 mm pilot hole with a 20 s distraction (``ProtocolConfig``). Trials run as Dask tasks
(``batch.run_batch``: a LocalCluster over the machine's cores, or a running scheduler), each
worker building its own Diagram; every trial has its own seed, so a parallel run gives exactly
the serial run's numbers, and a rerun into the same folder skips the trials already done.

Output folder: ``trials.csv`` (one row per trial, written as each finishes: ``results.py``),
``trials/p<i>_<setting>.npz`` (the logged signals), ``summary.json`` (mean and SD per setting,
paired differences of shared control against each baseline: ``summarize``),
``fig_metrics.png`` (like the paper's Fig. 6) and ``fig_overview.png`` (participant 0's shared
trial, like Fig. 7).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ortho_drake.analysis.metrics import METRICS
from ortho_drake.analysis.statistics import holm, paired_comparison
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.config.scenario import Scenario
from ortho_drake.study.batch import Batch, TrialJob, run_batch
from ortho_drake.study.population import SETTINGS, setting_order, trial_scenario
from ortho_drake.study.replay import write_replay

# Settings by wall time per trial with the default scenario (shared: the gaze pipeline; human:
# the longest completion time; robot: the shortest).
SLOWEST_FIRST = ("shared", "human", "robot")


class StudyError(ValueError):
    """A study cannot run as asked; the message says which argument and why."""


def check_output(out_dir: Path) -> None:
    """Makes ``out_dir``/trials, or says why it cannot (StudyError)."""
    try:
        (out_dir / "trials").mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise StudyError(f"output folder {str(out_dir)!r} is not writable: {e}") from None


def study_jobs(scenario: Scenario, participants: int, force_w1: bool = False,
               settings: tuple[str, ...] = SETTINGS) -> list[TrialJob]:
    """The study's trials, longest first (so the workers do not end waiting on one long
    trial; the order changes nothing else). ``force_w1``: the shared setting with the
    attention model disabled (w forced to 1)."""
    jobs = []
    for i in range(participants):
        for k, setting in enumerate(setting_order(scenario, i)):
            if setting not in settings:
                continue
            s = trial_scenario(scenario, i, setting)
            if force_w1 and setting == "shared":
                s.setting = "robot"  # the attention model disabled: w forced to 1
            jobs.append(TrialJob.of({"participant": i, "setting": setting, "order": k}, s,
                                    f"trials/p{i}_{setting}.npz"))
    jobs.sort(key=lambda job: SLOWEST_FIRST.index(dict(job.labels)["setting"]))
    return jobs


def run_trials(scenario: Scenario, participants: int, out_dir: Path, workers: int | None = None,
               progress: bool = False, force_w1: bool = False,
               settings: tuple[str, ...] = SETTINGS, scheduler: str | None = None,
               fresh: bool = False) -> Batch:
    """Runs P x 3 trials as Dask tasks (``workers.run_tasks``: a LocalCluster of ``workers``
    processes, or the scheduler at ``scheduler``; ``progress`` draws a bar on stderr), skipping
    those already in ``out_dir`` (unless ``fresh``); the batch's rows are in (participant,
    setting) order. ``settings`` restricts the settings run; ``force_w1`` runs the shared
    setting with the attention model disabled (w forced to 1)."""
    if participants < 1:
        raise StudyError(f"participants = {participants}: the study needs at least 1")
    if workers is not None and workers < 1:
        raise StudyError(f"workers = {workers}: must be at least 1")
    preflight(scenario)
    out_dir = Path(out_dir)
    check_output(out_dir)
    batch = run_batch(study_jobs(scenario, participants, force_w1, settings), out_dir,
                      scenario, workers, scheduler, progress, fresh, "study")
    batch.rows.sort(key=lambda r: (r["participant"], SETTINGS.index(r["setting"])))
    return batch


def _mean_sd(v: np.ndarray) -> dict:
    v = v[~np.isnan(v)]
    return {"n": int(v.size), "mean": float(np.mean(v)) if v.size else float("nan"),
            "sd": float(np.std(v, ddof=1)) if v.size > 1 else 0.0}


def summarize(rows: list[dict]) -> dict:
    """Mean and SD per setting; paired differences of shared control vs the baselines
    (``statistics.paired_comparison``: Wilcoxon p, rank-biserial r, bootstrap interval of the
    median; and the Holm-adjusted p across the metrics)."""
    participants = sorted({r["participant"] for r in rows})
    by = {(r["participant"], r["setting"]): r for r in rows}
    summary: dict = {"participants": len(participants), "settings": {}, "shared_minus": {}}
    for setting in SETTINGS:
        vals = {m: np.array([by[p, setting][m] for p in participants]) for m in METRICS}
        # A hole not finished in protocol.duration has no completion time (NaN): the mean and
        # SD are over the trials that have the metric, and "n" says how many.
        summary["settings"][setting] = {m: _mean_sd(v) for m, v in vals.items()}
    for other in ("robot", "human"):
        entry = {m: paired_comparison(np.array([by[p, "shared"][m] - by[p, other][m]
                                                for p in participants]))
                 for m in METRICS}
        adjusted = holm([entry[m]["wilcoxon_p"] for m in METRICS])
        for m, p_holm in zip(METRICS, adjusted, strict=True):
            entry[m]["holm_p"] = p_holm
        summary["shared_minus"][other] = entry
    return summary


def format_table(summary: dict) -> str:
    """The printed table: mean ± SD per setting, and the paired differences."""
    names = {"distraction_displacement_m": ("movement in distraction", "mm", 1e3),
             "distraction_std_m": ("SD of position in distraction", "mm", 1e3),
             "distraction_path_m": ("path length in distraction", "mm", 1e3),
             "impulse_Ns": ("impulse of the participant", "N·s", 1.0),
             "completion_time_s": ("completion time", "s", 1.0),
             "max_lateral_m": ("max lateral deviation", "mm", 1e3),
             "peak_thrust_N": ("peak thrust", "N", 1.0)}
    lines = [f"{'metric':36s}" + "".join(f"{s:>18s}" for s in SETTINGS)
             + f"{'shared-robot':>18s}{'shared-human':>18s}"]
    for m, (label, unit, k) in names.items():
        cells = []
        for s in SETTINGS:
            e = summary["settings"][s][m]
            cells.append(f"{e['mean'] * k:9.3g} ± {e['sd'] * k:<6.2g}")
        for other in ("robot", "human"):
            e = summary["shared_minus"][other][m]
            shown = summary["participants"] >= 6 and np.isfinite(e["wilcoxon_p"])
            p = f" p={e['wilcoxon_p']:.2g}" if shown else ""
            cells.append(f"{e['mean'] * k:9.3g}{p:>9s}")
        lines.append(f"{label + ' (' + unit + ')':36s}" + "".join(f"{c:>18s}" for c in cells))
    lines.append(f"(mean ± SD over {summary['participants']} participants; paired differences "
                 "with a Wilcoxon signed-rank p-value from 6 participants on)")
    n = summary["participants"]
    unfinished = {s: n - summary["settings"][s]["completion_time_s"]["n"] for s in SETTINGS}
    if any(unfinished.values()):
        lines.append("(holes not finished within protocol.duration: " + ", ".join(
            f"{s} {k} of {n}" for s, k in unfinished.items()) + "; their completion time is "
            "left out of the mean and their pairs out of the paired comparison)")
    return "\n".join(lines)


def json_safe(value):
    """The summary with NaN (a statistic undefined for these data) as null: strict JSON."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_outputs(rows: list[dict], out_dir: Path) -> dict:
    """summary.json and the two figures (trials.csv is the batch's); returns the summary."""
    from ortho_drake.analysis.plots import metrics_figure, overview_figure  # matplotlib

    out_dir = Path(out_dir)
    summary = summarize(rows)
    (out_dir / "summary.json").write_text(
        json.dumps(json_safe(summary), indent=2, sort_keys=True, allow_nan=False) + "\n")
    metrics_figure(rows, out_dir / "fig_metrics.png")
    first = min(r["participant"] for r in rows)
    with np.load(out_dir / "trials" / f"p{first}_shared.npz") as logs:
        overview_figure(dict(logs), out_dir / "fig_overview.png",
                        f"Participant {first}, attention-based shared control")
    return summary


def parse_replay(text: str, participants: int) -> tuple[int, str]:
    """``"P:SETTING"`` (e.g. ``"0:shared"``) -> (P, SETTING), checked against the study."""
    index, sep, setting = text.partition(":")
    if not sep or not index.strip().isdigit():
        raise StudyError(f"replay = {text!r}: expected PARTICIPANT:SETTING, e.g. 0:shared")
    index, setting = int(index), setting.strip()
    if index >= participants:
        raise StudyError(f"replay participant = {index}: the study has participants "
                         f"0..{participants - 1}")
    if setting not in SETTINGS:
        raise StudyError(f"replay setting = {setting!r}: must be one of {', '.join(SETTINGS)}")
    return index, setting


def replay_path(out_dir: Path, index: int, setting: str) -> Path:
    return Path(out_dir) / f"replay_p{index}_{setting}.html"


class StudyRun(NamedTuple):
    summary: dict
    batch: Batch


def run_study(scenario: Scenario, participants: int = 3, out_dir: Path = Path("out/study"),
              workers: int | None = None, progress: bool = False,
              replay: str | None = None, scheduler: str | None = None,
              fresh: bool = False) -> StudyRun:
    """Runs the study (the trials not yet in ``out_dir``; all with ``fresh``) and writes every
    output; returns the summary and the batch. ``replay`` = ``"P:SETTING"`` also writes that
    trial's Meshcat replay (``replay_pP_SETTING.html``)."""
    chosen = parse_replay(replay, participants) if replay is not None else None
    batch = run_trials(scenario, participants, out_dir, workers, progress,
                       scheduler=scheduler, fresh=fresh)
    summary = write_outputs(batch.rows, out_dir)
    if chosen is not None:
        write_replay(trial_scenario(scenario, *chosen), replay_path(out_dir, *chosen))
    return StudyRun(summary, batch)
