"""The example gaze recording the package ships (``ortho_drake/data/example_gaze.csv``).

Ten seconds of the default participant's gaze as the simulated HoloLens 2 reports it (30 Hz,
seed 0), attending for 4 s, distracted to the external display for 3 s, then attending again,
written by the CSV writer of ``systems/station/gaze_replay.py``. Try it with
``ortho-drake simulate --setting shared --scenario_text "{gaze_replay: example_gaze.csv}"``.
Run ``python -m ortho_drake.builders.example_gaze`` to rewrite it (a test checks it matches).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ortho_drake.builders.attention_pipeline import run_gaze_only
from ortho_drake.config.resources import EXAMPLE_GAZE
from ortho_drake.config.scenario import load_scenario
from ortho_drake.systems.station.gaze_replay import write_gaze_csv

DURATION = 10.0  # s
SCENARIO = ("{protocol: {distraction_onset: time, distraction_start: 4.0, "
            "distraction_duration: 3.0, duration: 10.0}}")


def example_samples() -> np.ndarray:
    """The recording's samples (N x 15), simulated afresh."""
    return run_gaze_only(load_scenario(scenario_text=SCENARIO), DURATION)["sample"]


def write_example(path: Path = EXAMPLE_GAZE) -> Path:
    write_gaze_csv(path, example_samples())
    return path


if __name__ == "__main__":
    print(f"wrote {write_example()}")
