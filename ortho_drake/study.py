"""The user study in simulation (paper Sec. IV): P virtual participants x 3 settings.

Each participant (``population.participant``) does full robot control (w = 1), full human
control (w = 0) and attention-based shared control in a randomized, seeded order, drilling the
30 mm pilot hole with a 20 s distraction (``ProtocolConfig``). Trials run in parallel over the
machine's cores, each worker building its own Diagram; every trial has its own seed, so a
parallel run gives exactly the serial run's numbers.

Output folder: ``trials.csv`` (metrics per trial), ``summary.json`` (mean and SD per setting,
paired differences of shared control against each baseline with a Wilcoxon signed-rank p-value
when P >= 6), ``trials/p<i>_<setting>.npz`` (the logged signals), ``fig_metrics.png`` (like the
paper's Fig. 6) and ``fig_overview.png`` (participant 0's shared trial, like Fig. 7).
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from ortho_drake.logs import write_npz
from ortho_drake.metrics import METRICS, trial_metrics
from ortho_drake.population import SETTINGS, setting_order, trial_scenario
from ortho_drake.progress import bar
from ortho_drake.scenario import Scenario, dump_scenario, load_scenario
from ortho_drake.statistics import holm, paired_comparison
from ortho_drake.workers import run_parallel

# Settings by wall time per trial with the default scenario (shared: the gaze pipeline; human:
# the longest completion time; robot: the shortest).
SLOWEST_FIRST = ("shared", "human", "robot")


class StudyError(ValueError):
    """A study cannot run as asked; the message says which argument and why."""


def _run_one(job: tuple[str, int, int, str, str, bool]) -> dict:
    """Worker: one trial. Returns its metrics row (the logs are written to disk)."""
    from ortho_drake.trial import run_trial

    text, index, order, setting, out_dir, force_w1 = job
    base = load_scenario(scenario_text=text)
    s = trial_scenario(base, index, setting)
    if force_w1 and setting == "shared":
        s.setting = "robot"  # the attention model disabled: w forced to 1
    logs, _ = run_trial(s)
    write_npz(Path(out_dir) / "trials" / f"p{index}_{setting}.npz", logs)
    row = {"participant": index, "setting": setting, "order": order, "seed": s.seed}
    row.update(trial_metrics(logs))
    return row


def check_output(out_dir: Path) -> None:
    """Makes ``out_dir``/trials, or says why it cannot (StudyError)."""
    try:
        (out_dir / "trials").mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise StudyError(f"output folder {str(out_dir)!r} is not writable: {e}") from None


def run_trials(scenario: Scenario, participants: int, out_dir: Path, workers: int | None = None,
               progress: bool = False, force_w1: bool = False,
               settings: tuple[str, ...] = SETTINGS) -> list[dict]:
    """Runs P x 3 trials (in parallel over ``workers`` processes; ``progress`` draws a bar on
    stderr); returns the metric rows in (participant, setting) order. ``settings`` restricts
    the settings run; ``force_w1`` runs the shared setting with the attention model disabled
    (w forced to 1)."""
    if participants < 1:
        raise StudyError(f"participants = {participants}: the study needs at least 1")
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise StudyError(f"workers = {workers}: must be at least 1")
    out_dir = Path(out_dir)
    check_output(out_dir)
    text = dump_scenario(scenario)
    jobs = [(text, i, k, setting, str(out_dir), force_w1) for i in range(participants)
            for k, setting in enumerate(setting_order(scenario, i)) if setting in settings]
    # Longest trials first, so the pool does not end waiting on one long trial (the order
    # changes nothing else: every trial has its own seed and rows are sorted below).
    jobs.sort(key=lambda job: SLOWEST_FIRST.index(job[3]))
    # The bar is drawn before the first trial starts and counts trials as they finish.
    with bar(len(jobs), f"study ({min(workers, len(jobs))} workers)", "trials",
             progress) as shown:
        rows = run_parallel(_run_one, jobs, workers, lambda: shown.update(1))
    return sorted(rows, key=lambda r: (r["participant"], SETTINGS.index(r["setting"])))


def summarize(rows: list[dict]) -> dict:
    """Mean and SD per setting; paired differences of shared control vs the baselines
    (``statistics.paired_comparison``: Wilcoxon p, rank-biserial r, bootstrap interval of the
    median; and the Holm-adjusted p across the metrics)."""
    participants = sorted({r["participant"] for r in rows})
    by = {(r["participant"], r["setting"]): r for r in rows}
    summary: dict = {"participants": len(participants), "settings": {}, "shared_minus": {}}
    for setting in SETTINGS:
        vals = {m: np.array([by[p, setting][m] for p in participants]) for m in METRICS}
        summary["settings"][setting] = {
            m: {"mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if len(v) > 1
                else 0.0} for m, v in vals.items()}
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
    """trials.csv, summary.json and the two figures; returns the summary."""
    from ortho_drake.plots import metrics_figure, overview_figure

    out_dir = Path(out_dir)
    with open(out_dir / "trials.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for r in rows:
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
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


def run_study(scenario: Scenario, participants: int = 3, out_dir: Path = Path("out/study"),
              workers: int | None = None, progress: bool = False,
              replay: str | None = None) -> dict:
    """Runs the study and writes every output; returns the summary. ``replay`` =
    ``"P:SETTING"`` also writes that trial's Meshcat replay (``replay_pP_SETTING.html``)."""
    chosen = parse_replay(replay, participants) if replay is not None else None
    rows = run_trials(scenario, participants, out_dir, workers, progress)
    summary = write_outputs(rows, out_dir)
    if chosen is not None:
        from ortho_drake.replay import write_replay

        write_replay(trial_scenario(scenario, *chosen), replay_path(out_dir, *chosen))
    return summary
