"""Self-contained Meshcat replays of a trial: Drake's Meshcat recording, saved with
``StaticHtml`` as one .html file that opens offline in a browser.

Used by ``ortho-drake simulate --record FILE.html`` and ``ortho-drake study --replay P:SETTING``.
Every system of a trial is discrete, so drawing and recording it changes no simulated value:
the replay shows exactly the run the logs hold.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams

from ortho_drake.builders.trial import build_trial, simulate_trial
from ortho_drake.config.scenario import Scenario


def local_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server bound to localhost (nothing is exposed outside): on ``port``, by
    default the first free one from 7000 (a stable URL to open), 0 for an ephemeral port."""
    params = MeshcatParams()
    params.host = "localhost"
    params.port = port
    return Meshcat(params)


def simulate_with_meshcat(scenario: Scenario, meshcat: Meshcat, record: Path | None = None,
                          interactive: bool = False, stop: Callable[[], bool] | None = None,
                          progress: Callable[[float], None] | None = None
                          ) -> dict[str, np.ndarray]:
    """Simulates one trial drawn in ``meshcat`` (``interactive``: the browser is the surgeon,
    see ``ortho_drake.visual.meshcat_controls``); with ``record``, writes the replay there;
    ``progress(t)`` is told the simulated time every second. Returns the logs."""
    trial = build_trial(scenario, meshcat=meshcat, interactive=interactive)
    if record is not None:
        record = Path(record)
        record.parent.mkdir(parents=True, exist_ok=True)
        meshcat.StartRecording()
    logs = simulate_trial(trial, scenario, stop=stop, progress=progress)
    if record is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        record.write_text(meshcat.StaticHtml())
    return logs


def write_replay(scenario: Scenario, html: Path) -> dict[str, np.ndarray]:
    """Re-simulates the trial ``scenario`` headless and writes its replay to ``html``."""
    return simulate_with_meshcat(scenario, local_meshcat(port=0), record=html)
