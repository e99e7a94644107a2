"""The study's figures: metrics per setting (like the paper's Fig. 6) and one trial's overview
(like its Fig. 7), drawn with matplotlib (Agg, no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ortho_drake.analysis.metrics import distraction_window, smooth  # noqa: E402
from ortho_drake.gaze.scene import is_surgery  # noqa: E402

COLORS = {"robot": "#d9822b", "human": "#3b75af", "shared": "#3a923a"}
SETTING_LABELS = {"robot": "robot (w = 1)", "human": "human (w = 0)",
                  "shared": "shared (attention)"}
# Every metric of the study's table: key, scale to the unit shown, title.
METRIC_PANELS = (("distraction_displacement_m", 1e3, "drill movement in distraction (mm)"),
                 ("distraction_std_m", 1e3, "SD of drill position in distraction (mm)"),
                 ("distraction_path_m", 1e3, "drill path length in distraction (mm)"),
                 ("impulse_Ns", 1.0, "impulse of the participant (N·s)"),
                 ("completion_time_s", 1.0, "completion time (s)"),
                 ("max_lateral_m", 1e3, "max lateral deviation (mm)"),
                 ("peak_thrust_N", 1.0, "peak thrust (N)"))


def metrics_figure(rows: list[dict], path: Path) -> plt.Figure:
    """One panel per metric of the table, each on its own scale: a bar per setting (mean, in
    the setting's colour, ± SD) and each participant's value; the legend names the settings."""
    settings = [s for s in COLORS if any(r["setting"] == s for r in rows)]
    participants = sorted({r["participant"] for r in rows})
    fig, grid = plt.subplots(2, 4, figsize=(13, 6.2))
    axes = grid.ravel()
    for ax, (key, scale, title) in zip(axes, METRIC_PANELS, strict=False):
        values = {s: np.array([r[key] * scale for r in rows if r["setting"] == s])
                  for s in settings}
        x = np.arange(len(settings))
        means = [float(np.nanmean(values[s])) for s in settings]
        bars = ax.bar(x, means, yerr=[np.nanstd(values[s], ddof=1) if len(values[s]) > 1 else 0
                                      for s in settings],
                      color=[COLORS[s] for s in settings], alpha=0.65, capsize=4)
        # The value on each bar: a small one (the robot's impulse) still reads.
        ax.bar_label(bars, labels=[f"{m:.3g}" for m in means], fontsize=8, padding=2)
        for p in participants:
            ys = [next(r[key] * scale for r in rows if r["setting"] == s
                       and r["participant"] == p) for s in settings]
            ax.plot(x, ys, "-o", color="0.25", lw=0.8, ms=3, alpha=0.7)
        ax.set_xticks(x, settings)
        ax.set_title(title, fontsize=9.5)
        ax.margins(y=0.12)  # room for the value labels
        ax.set_ylim(bottom=0.0)
        ax.grid(axis="y", alpha=0.3)
    legend = axes[-1]
    legend.axis("off")
    handles = [Patch(color=COLORS[s], alpha=0.65, label=f"{SETTING_LABELS[s]}: mean ± SD")
               for s in settings]
    handles.append(Line2D([], [], marker="o", color="0.25", lw=0.8, ms=3,
                          label="one participant"))
    legend.legend(handles=handles, loc="center", fontsize=9, frameon=False)
    fig.suptitle(f"Simulated user study, {len(participants)} participants "
                 "(lower is better)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    return fig


def _shade(ax, t: np.ndarray, mask: np.ndarray, color: str, alpha: float, label=None):
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color=color, alpha=alpha, lw=0,
                   label=label if k == 0 else None)


def overview_figure(logs: dict[str, np.ndarray], path: Path, title: str) -> plt.Figure:
    """Drilling and hand force, drill velocity, w and alpha over one trial; distraction red,
    gaze on surgery objects grey."""
    t = logs["t"]
    dt = float(np.median(np.diff(t)))
    phase = distraction_window(logs)
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    a1.plot(t, smooth(logs["thrust"][:, 0], dt), color="k", label="drilling force")
    a1.plot(t, smooth(logs["f_hand_Th"][:, 2], dt), color="#3b75af", label="participant force")
    a1.set_ylabel("force (N)")
    a2.plot(t, 1e3 * smooth(logs["depth"][:, 0], dt, deriv=1), color="k")
    a2.set_ylabel("drill velocity (mm/s)")
    a3.plot(t, logs["w"][:, 0], color="#3a923a", label="w")
    if "alpha" in logs:
        a3.plot(t, logs["alpha"][:, 0], color="#8c564b", ls="--", label="α (filtered)")
    if "classified" in logs:
        c = logs["classified"]
        on = (c[:, 1] == 0) & np.array([is_surgery(int(lab)) for lab in c[:, 2]])
        _shade(a3, t, on, "0.5", 0.25, "gaze on surgery objects")
    a3.set_ylabel("weight")
    a3.set_ylim(-0.05, 1.1)
    a3.set_xlabel("time (s)")
    for ax in (a1, a2, a3):
        _shade(ax, t, phase, "red", 0.12, "distraction")
        ax.grid(alpha=0.3)
    a1.legend(loc="upper right", fontsize=8)
    a3.legend(loc="lower right", fontsize=8)
    a1.set_title(title + " (force and velocity: Savitzky-Golay, 1 s)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    return fig


def sweep_figure(summary: dict, field: str, path: Path) -> plt.Figure:
    """One panel per metric: its mean against ``field`` with the bootstrap 95 % interval of
    the mean, a line per setting (colour) and per combination of the other varied fields'
    values (marker and line style)."""
    fields = summary["fields"]
    others = [f for f in fields if f != field]
    groups: dict = {}
    for entry in summary["points"]:
        rest = tuple(entry["point"][f] for f in others)
        groups.setdefault(rest, []).append(entry)
    markers, styles = "os^vDP*X", ("-", "--", ":", "-.")
    fig, grid = plt.subplots(2, 4, figsize=(13, 6.2))
    axes = grid.ravel()
    for ax, (key, scale, title) in zip(axes, METRIC_PANELS, strict=False):
        for setting in summary["settings"]:
            for g, entries in enumerate(groups.values()):
                entries = sorted(entries, key=lambda e: e["point"][field])
                x = [e["point"][field] for e in entries]
                if all(isinstance(v, int | float) for v in x) and len(x) > 1:
                    # Side by side, not on top of each other: a small offset per group.
                    x = np.array(x, float) + (g - (len(groups) - 1) / 2) * 0.012 * np.ptp(x)
                stats = [e["settings"][setting][key] for e in entries]
                y = np.array([s["mean"] * scale for s in stats])
                ci = np.array([[v if v is not None else np.nan for v in s["mean_ci95"]]
                               for s in stats], dtype=float) * scale
                ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], color=COLORS[setting],
                            marker=markers[g % len(markers)], ls=styles[g % len(styles)],
                            ms=4, lw=1, capsize=3, alpha=0.85)
        ax.set_title(title, fontsize=9.5)
        ax.set_xlabel(field, fontsize=8.5)
        ax.grid(alpha=0.3)
    legend = axes[-1]
    legend.axis("off")

    handles = [Line2D([], [], color=COLORS[s], lw=2, label=SETTING_LABELS[s])
               for s in summary["settings"]]
    if others:
        handles += [Line2D([], [], color="0.3", marker=markers[g % len(markers)],
                           ls=styles[g % len(styles)], ms=4,
                           label=", ".join(f"{f} = {v}" for f, v in zip(others, rest,
                                                                         strict=True)))
                    for g, rest in enumerate(groups)]
    legend.legend(handles=handles, loc="center", fontsize=8.5, frameon=False,
                  title="mean, 95 % interval")
    fig.suptitle(f"Sweep of {field}, {summary['participants']} participants per point",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return fig
