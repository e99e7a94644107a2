"""The Meshcat scene: paths, transforms that follow the simulation, the offline replay, and a
real headless Chromium rendering of it."""

import os
import shutil
import subprocess

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from ortho_drake.cli import main
from ortho_drake.scenario import load_scenario
from ortho_drake.trial import build_trial, simulate_trial


@pytest.fixture(scope="module")
def meshcat():
    params = MeshcatParams()
    params.host = "localhost"
    return Meshcat(params)


def test_scene_paths_exist_and_follow_the_run(meshcat):
    s = load_scenario(scenario_text="{setting: shared, protocol: {duration: 2.0, "
                                    "distraction_duration: 0.0}}")
    trial = build_trial(s, meshcat=meshcat)
    logs = simulate_trial(trial, s)
    for path in ("/ortho/bone", "/ortho/path", "/ortho/hole", "/ortho/room/haptic_device",
                 "/ortho/room/display", "/ortho/room/ar/vertebra", "/ortho/room/ar/path",
                 "/ortho/room/ar/drill", "/ortho/room/gaze/point", "/ortho/room/bars/w",
                 "/ortho/room/bars/alpha", "/ortho/room/bars/depth", "/drake/visualizer"):
        assert meshcat.HasPath(path), path
    overlay = trial.diagram.GetSubsystemByName("meshcat_overlay")
    # The AR drill is drawn at the handle: the overlay's last pose equals the scene's.
    x_final = logs["x_T"][-1]
    X = overlay.scene.X_R_drill(x_final)
    np.testing.assert_allclose(X.translation(), overlay.scene.X_RTh @ x_final, atol=1e-12)
    assert overlay.last_eye is None or np.all(np.isfinite(overlay.last_eye))


def test_record_writes_an_offline_replay_that_chromium_renders(tmp_path):
    html = tmp_path / "replay.html"
    rc = main(["simulate", "--setting", "robot", "--record", str(html), "--out", str(tmp_path),
               "--scenario_text", "{protocol: {duration: 1.0, distraction_duration: 0.0}}"])
    assert rc == 0
    text = html.read_text()
    assert "animation" in text and len(text) > 100_000
    chromium = shutil.which("chromium")
    if chromium is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (.ci/run installs Debian's chromium)")
        pytest.skip("chromium not installed on this machine")
    shot = tmp_path / "shot.png"
    subprocess.run([chromium, "--headless", "--no-sandbox", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update",
                    "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}",
                    "--window-size=1000,700", f"--screenshot={shot}", html.as_uri()],
                   check=True, capture_output=True, timeout=120)
    import matplotlib.image

    img = matplotlib.image.imread(shot)[40:, :, :3]  # below the "Open Controls" bar
    assert img.std() > 0.02  # not blank
    r, g, b = img[:, :, 0], img[:, :, 1], img[:, :, 2]
    # The white drill: bright and neutral (the background is bluish grey, b - r ~ 0.05).
    white = (r > 0.8) & (np.abs(b - r) < 0.015) & (np.abs(g - r) < 0.015)
    blue = (b > 0.6) & (r < 0.45)  # the UR5's blue links
    assert white.sum() > 20 and blue.sum() > 50
