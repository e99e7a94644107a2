"""Many trials: virtual participants, the study, sweeps, the fault campaign, where they run and how
their results are kept."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # A batch of trials — the study's, a sweep's — run as tasks (``workers.run_tasks``), each result
    # written as it arrives (``results.ResultsTable``), the trials already done skipped
    "batch": (
        "Interrupted", "TrialJob", "Batch", "run_job", "run_batch",
    ),
    # The fault campaign
    "fault_campaign": (
        "campaign_scenario", "evaluate", "run_campaign", "format_campaign",
    ),
    # Virtual participants for the simulated user study
    "population": (
        "participant", "setting_order", "trial_scenario",
    ),
    # Progress bars on the terminal (tqdm), for the runs that take longer than a few seconds
    "progress": (
        "wanted", "bar",
    ),
    # Self-contained Meshcat replays of a trial: Drake's Meshcat recording, saved with
    # ``StaticHtml`` as one .html file that opens offline in a browser
    "replay": (
        "local_meshcat", "simulate_with_meshcat", "write_replay",
    ),
    # A batch of trials' results, written as each trial finishes, so an interrupted run resumes
    "results": (
        "trial_key", "ResultsError", "ResultsTable",
    ),
    # The user study in simulation (paper Sec. IV)
    "study": (
        "StudyError", "check_output", "study_jobs", "run_trials", "summarize", "format_table",
        "json_safe", "write_outputs", "parse_replay", "replay_path", "StudyRun", "run_study",
    ),
    # Parameter sweeps
    "sweep": (
        "SweepError", "SweepSpec", "parse_vary", "load_spec", "describe", "sweep_jobs", "run_sweep",
        "summarize_sweep", "format_sweep",
    ),
    # Where trials run
    "workers": (
        "SchedulerError", "scheduler_address", "run_tasks",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
