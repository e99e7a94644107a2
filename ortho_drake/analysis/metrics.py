"""The user study's metrics (paper Sec. IV.B), the one summary of a trial, and the smoothing
the plots use.

Per trial, from the logs of ``trial.simulate_trial`` (``trial_metrics``):
- ``distraction_displacement_m``: the drill tip's displacement from the start of the
  distraction phase to its end (|p(t_end) - p(t_start)|), the paper's "drill movement";
- ``distraction_path_m``: the tip's path length over the phase (tremor inflates it);
- ``distraction_std_m``: the standard deviation of the tip position over the phase (root of the
  summed per-axis variances);
- ``impulse_Ns``: the impulse the participant exerted over the whole task, integral of
  |f_hand| dt up to the hole's completion (or the end of the run);
- ``completion_time_s``, ``max_lateral_m`` (deviation from the plan), ``peak_thrust_N``.

``trial_summary`` is what ``ortho-drake simulate`` prints: these metrics and
``depth_reached_m`` (the deepest cut), ``simulated_s`` and ``peak_handle_force_command_N``.
With a real world (hardware) there is no ground truth: the tip's metrics are NaN and the depth
reached is the measured one (``depth_measured``), and the summary adds how the run kept real
time (``realtime_rate``, ``overruns``, ``lag_p50_s``, ``lag_p99_s``, ``max_lag_s``,
``cpu_load``: ``builders/simulation.py``).

Plots smooth force and velocity with a Savitzky-Golay filter of 1 s window (scipy), as the
paper did.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

METRICS = ("distraction_displacement_m", "distraction_path_m", "distraction_std_m",
           "impulse_Ns", "completion_time_s", "max_lateral_m", "peak_thrust_N")


def distraction_window(logs: dict[str, np.ndarray]) -> np.ndarray:
    """Boolean mask of the log samples inside the distraction phase."""
    return logs["attending"][:, 0] < 0.5


def hand_impulse(t: np.ndarray, f_hand: np.ndarray, until: float = np.inf) -> float:
    """The participant's impulse, integral of |f_hand| dt over the samples up to ``until``
    (N*s; each sample held until the next)."""
    dt = np.diff(t, append=t[-1])
    task = t <= until
    return float(np.sum(np.linalg.norm(f_hand, axis=1)[task] * dt[task]))


def trial_metrics(logs: dict[str, np.ndarray]) -> dict[str, float]:
    """The study's metrics of one trial (module docstring)."""
    t = logs["t"]
    phase = distraction_window(logs)
    done = float(logs["completion_time"][0])
    out = {name: float("nan") for name in METRICS}
    out["impulse_Ns"] = hand_impulse(t, logs["f_hand_Th"], done if np.isfinite(done) else np.inf)
    out["completion_time_s"] = done
    if "p_tip_T" not in logs:  # a real world: no ground truth
        return out
    p = logs["p_tip_T"]
    if phase.any():
        q = p[phase]
        out["distraction_displacement_m"] = float(np.linalg.norm(q[-1] - q[0]))
        out["distraction_path_m"] = float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))
        out["distraction_std_m"] = float(np.sqrt(np.sum(np.var(q, axis=0))))
    out["max_lateral_m"] = float(np.max(logs["lateral_offset"]))
    out["peak_thrust_N"] = float(np.max(logs["thrust"]))
    return out


def trial_summary(logs: dict[str, np.ndarray]) -> dict[str, float]:
    """The metrics with the depth reached, the simulated time and the peak force command."""
    depth = logs["front"] if "front" in logs else logs["depth_measured"]
    summary = {"depth_reached_m": float(np.max(depth)),
               **trial_metrics(logs),
               "simulated_s": float(logs["t"][-1]),
               "peak_handle_force_command_N": float(np.max(np.linalg.norm(logs["f_cmd_Th"],
                                                                           axis=1)))}
    for name in ("realtime_rate", "overruns", "lag_p50_s", "lag_p99_s", "max_lag_s", "cpu_load"):
        if name in logs:
            summary[name] = float(logs[name][0])
    return summary


def latched(logs: dict[str, np.ndarray]) -> dict[str, float]:
    """The reasons that latched the safe state in a run's logs (``safety_reasons``; not the
    limiting ones, which only hold the feed back), each with the first time it was on (s), in
    the supervisor's order."""
    from ortho_drake.systems.controller.safety import LIMITING, REASONS

    first = {}
    for i, name in enumerate(REASONS):
        on = np.flatnonzero(logs["safety_reasons"][:, i] > 0.5)
        if name not in LIMITING and on.size:
            first[name] = float(logs["t"][on[0]])
    return first


def smooth(y: np.ndarray, dt: float, window: float = 1.0, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay smoothing (order 2) over ``window`` seconds; ``deriv`` = 1 gives the
    smoothed rate of change (per second)."""
    n = max(int(round(window / dt)) | 1, 5)  # odd, at least 5 samples
    if len(y) < n:
        return np.asarray(y, dtype=float)
    return savgol_filter(y, n, 2, deriv=deriv, delta=dt, axis=0)
