"""The fault campaign: every fault of ``CAMPAIGN`` in every setting, each a whole trial, in
parallel like the study, with a table of what the safety supervisor made of it.

Per fault and setting: the deepest the drill went past the plan (mm), the largest lateral
deviation (mm), how long after the fault began (for a far cortex: after the tip passed it)
the supervisor first cut the feed or took the safe state (s), whether the hole was finished,
which rules fired, and pass/fail against the limits:

- depth: never past the plan + ``safety.depth_margin`` (with a far cortex before the plan:
  never past the breach + the margin);
- lateral: never past ``safety.lateral_limit``;
- the rule a fault must fire (``EXPECTED``) fired, and where a deadline applies within it +
  ``REACTION`` (a stale stream: its timeout; a dropped command: the control box's speedj
  timeout + the ack timeout).

The operator resets the supervisor ``RESET_AFTER`` s after each fault ends (as one would,
once the stream is back), so a recovered trial can still finish its hole.

Output folder: ``faults.csv`` (one row per fault and setting) and ``trials/<fault>_<setting>
.npz`` (the logs).
"""

from __future__ import annotations

import copy
import csv
import os
from pathlib import Path

import numpy as np

from ortho_drake.builders.faults import COMMAND_TIMEOUT
from ortho_drake.builders.logs import write_npz
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.builders.trial import run_trial
from ortho_drake.config.scenario import (
    FaultConfig,
    Scenario,
    ScenarioError,
    dump_scenario,
    load_scenario,
    validate,
)
from ortho_drake.study.batch import Interrupted
from ortho_drake.study.progress import bar
from ortho_drake.study.study import StudyError, check_output
from ortho_drake.study.workers import run_tasks
from ortho_drake.systems.controller.safety import MODES, REASONS

SETTINGS = ("robot", "human", "shared")
START = 20.0  # s: by default the faults begin mid-hole (about 6 mm deep in every setting)
RESET_AFTER = 1.0  # s after a fault ends, the operator resets
REACTION = 0.05  # s: the safe state may follow a stream's limit by this much (its sampling)


def _blinks() -> list[FaultConfig]:
    return [FaultConfig("gaze_dropout", 0.8 * i, 0.15) for i in range(6)]


# name -> the faults of one campaign entry (a list: blinks are several short dropouts), with
# times from the campaign's start.
CAMPAIGN = {
    "blinks": _blinks(),
    "gaze_dropout_3s": [FaultConfig("gaze_dropout", 0.0, 3.0)],
    "gaze_loss_2s": [FaultConfig("gaze_loss", 0.0, 2.0)],
    "gaze_noise_3deg": [FaultConfig("gaze_noise", 0.0, 10.0, 3.0)],
    "gaze_bias_5deg": [FaultConfig("gaze_bias", 0.0, 10.0, 5.0)],
    "ft_spikes_100N": [FaultConfig("ft_spike", 0.0, 5.0, 100.0, 0.5)],
    "ft_drift_0.5N_per_s": [FaultConfig("ft_drift", 0.0, 10.0, 0.5)],
    "ft_dropout_0.5s": [FaultConfig("ft_dropout", 0.0, 0.5)],
    "command_delay_50ms": [FaultConfig("command_delay", 0.0, 10.0, 0.05)],
    "command_delay_200ms": [FaultConfig("command_delay", 0.0, 2.0, 0.2)],
    "command_drop_0.5s": [FaultConfig("command_drop", 0.0, 0.5)],
    "hand_spikes_8N": [FaultConfig("hand_spike", 0.0, 5.0, 8.0, 1.0)],
    "hand_release_5s": [FaultConfig("hand_release", 0.0, 5.0)],
    "far_cortex_20mm": [FaultConfig("far_cortex", 0.0, 1.0, 0.02)],
}
# The rule a fault must fire (in the settings where its stream is watched) and its deadline
# from the fault's start, a function of the scenario (None: no deadline). A dropped command
# can only be seen once the arm stops executing it (the control box's speedj timeout, then
# the ack timeout); a delayed one only when the command changes by more than the driver's
# tolerance within the delay (a steady feed, delayed, is the same feed), so it has no deadline.
EXPECTED = {
    "gaze_loss_2s": ("gaze_stale", lambda s: s.hardware.gaze.timeout, ("shared",)),
    "ft_dropout_0.5s": ("ft_stale", lambda s: s.hardware.ft.timeout, SETTINGS),
    "command_delay_200ms": ("ur5_not_running", None, SETTINGS),
    "command_drop_0.5s": ("ur5_not_running",
                          lambda s: COMMAND_TIMEOUT + s.hardware.ur5.ack_timeout, SETTINGS),
    "far_cortex_20mm": ("breakthrough", None, SETTINGS),
}
COLUMNS = ("fault", "setting", "past_plan_mm", "lateral_mm", "to_stop_s", "finished",
           "rules", "pass", "why")


def campaign_scenario(base: Scenario, name: str, setting: str, start: float = START
                      ) -> Scenario:
    """The base scenario in ``setting`` with the faults of campaign entry ``name``, from
    ``start`` s."""
    s = copy.deepcopy(base)
    s.setting = setting
    s.faults = [copy.deepcopy(f) for f in CAMPAIGN[name]]
    for fault in s.faults:
        if fault.kind != "far_cortex":
            fault.start += start
    return preflight(validate(s))


def _resets(s: Scenario) -> list[float]:
    ends = sorted({f.start + f.duration for f in s.faults if f.kind != "far_cortex"})
    return [t + RESET_AFTER for t in ends if t + RESET_AFTER < s.protocol.duration]


def evaluate(name: str, s: Scenario, logs: dict) -> dict:
    """The campaign's row for one trial's logs."""
    t, depth = logs["t"], logs["depth"][:, 0]
    plan = s.protocol.target_depth
    cortices = [f.size for f in s.faults if f.kind == "far_cortex"]
    depth_limit = min([plan, *cortices]) + s.safety.depth_margin
    lateral = float(logs["lateral_offset"][:, 0].max())
    if cortices:  # the fault begins where the drill reaches the breach
        past = np.flatnonzero(depth > min(cortices))
        start = float(t[past[0]]) if past.size else float(t[-1])
    else:
        start = min(f.start for f in s.faults)
    mode = logs["safety_mode"][:, 0]
    stopped = np.flatnonzero((mode >= MODES.index("feed_stopped")) & (t >= start - 1e-9))
    to_stop = float(t[stopped[0]] - start) if stopped.size else float("nan")
    flags = logs["safety_reasons"]
    rules = [r for i, r in enumerate(REASONS) if flags[:, i].max() > 0.5]
    why = []
    if depth.max() > depth_limit + 1e-6:
        why.append(f"depth {1e3 * depth.max():.3f} mm past the limit {1e3 * depth_limit} mm")
    if lateral > s.safety.lateral_limit:
        why.append(f"lateral {1e3 * lateral:.3f} mm")
    if name in EXPECTED and s.setting in EXPECTED[name][2]:
        rule, deadline, _ = EXPECTED[name]
        if rule not in rules:
            why.append(f"{rule} did not fire")
        elif deadline is not None and not to_stop <= deadline(s) + REACTION:
            why.append(f"safe state after {to_stop:.3f} s > {deadline(s) + REACTION:.3f} s")
    return {"fault": name, "setting": s.setting,
            "past_plan_mm": round(1e3 * (depth.max() - plan), 3),
            "lateral_mm": round(1e3 * lateral, 3),
            "to_stop_s": round(to_stop, 3) if np.isfinite(to_stop) else "",
            "finished": bool(np.isfinite(logs["completion_time"][0])),
            "rules": " ".join(rules), "pass": not why, "why": "; ".join(why)}


def _run_one(job: tuple[str, str, str, str, float]) -> dict:
    text, name, setting, out_dir, start = job
    s = campaign_scenario(load_scenario(scenario_text=text), name, setting, start)
    logs, _ = run_trial(s, resets=_resets(s))
    write_npz(Path(out_dir) / "trials" / f"{name}_{setting}.npz", logs)
    return evaluate(name, s, logs)


def run_campaign(scenario: Scenario, out_dir: Path, faults: tuple[str, ...] | None = None,
                 settings: tuple[str, ...] = SETTINGS, workers: int | None = None,
                 start: float = START, progress: bool = False) -> list[dict]:
    """Runs the campaign (all of ``CAMPAIGN`` or the names in ``faults``) in ``settings``,
    the faults from ``start`` s (``progress``: a bar on stderr); writes ``faults.csv`` and
    returns its rows, in campaign order."""
    names = tuple(CAMPAIGN) if not faults else faults
    for name in names:
        if name not in CAMPAIGN:
            raise StudyError(f"--only {name!r}: not a campaign fault (one of {list(CAMPAIGN)})")
    for setting in settings:
        if setting not in SETTINGS:
            raise StudyError(f"--settings {setting!r}: must be one of {SETTINGS}")
    if scenario.faults:
        raise ScenarioError(f"faults ({len(scenario.faults)} given): the campaign sets each "
                            "trial's faults itself; run the scenario without them")
    for name in names:  # every trial's scenario valid before any runs
        for setting in settings:
            campaign_scenario(scenario, name, setting, start)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise StudyError(f"workers = {workers}: must be at least 1")
    out_dir = Path(out_dir)
    check_output(out_dir)
    text = dump_scenario(scenario)
    jobs = [(text, name, setting, str(out_dir), start) for name in names
            for setting in settings]
    with bar(len(jobs), f"fault campaign ({min(workers, len(jobs))} workers)", "trials",
             progress) as shown:
        rows = []
        try:
            for row in run_tasks(_run_one, jobs, workers):
                rows.append(row)
                shown.update(1)
        except KeyboardInterrupt:
            raise Interrupted(f"interrupted after {len(rows)} of {len(jobs)} campaign trials; "
                              f"faults.csv is written when the campaign ends, so rerun it "
                              "whole") from None
    order = {(job[1], job[2]): i for i, job in enumerate(jobs)}
    rows.sort(key=lambda r: order[(r["fault"], r["setting"])])
    with open(out_dir / "faults.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def format_campaign(rows: list[dict]) -> str:
    """The campaign's table, as printed."""
    header = (f"{'fault':<22}{'setting':<9}{'past plan (mm)':>15}{'lateral (mm)':>14}"
              f"{'to stop (s)':>13}{'finished':>10}  {'rules fired':<42}{'pass':<5}")
    lines = [header]
    for r in rows:
        stop = f"{r['to_stop_s']:.3f}" if r["to_stop_s"] != "" else "-"
        lines.append(f"{r['fault']:<22}{r['setting']:<9}{r['past_plan_mm']:>15.3f}"
                     f"{r['lateral_mm']:>14.3f}{stop:>13}{'yes' if r['finished'] else 'no':>10}"
                     f"  {r['rules'] or '-':<42}{'PASS' if r['pass'] else 'FAIL':<5}"
                     + (f"  ({r['why']})" if r["why"] else ""))
    passed = sum(r["pass"] for r in rows)
    lines.append(f"{passed} of {len(rows)} pass (depth <= plan or breach + margin, lateral <= "
                 "limit, expected rule in time)")
    return "\n".join(lines)
