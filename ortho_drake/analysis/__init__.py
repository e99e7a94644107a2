"""What a trial and a study measure: metrics, paired statistics, figures."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The user study's metrics (paper Sec. IV.B), the one summary of a trial, and the smoothing the
    # plots use
    "metrics": (
        "distraction_window", "hand_impulse", "trial_metrics", "trial_summary", "latched",
        "smooth",
    ),
    # The study's figures
    "plots": (
        "metrics_figure", "overview_figure", "sweep_figure",
    ),
    # Paired comparisons of two settings over the same participants
    "statistics": (
        "rank_biserial", "paired_comparison", "mean_interval", "holm",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
