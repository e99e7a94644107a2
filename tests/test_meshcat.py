"""The Meshcat scene: paths, transforms that follow the simulation, the offline replay, and a
real headless Chromium rendering of it."""

import os
import shutil
import subprocess

import msgpack
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from ortho_drake.builders.logs import read_logs
from ortho_drake.builders.trial import build_trial
from ortho_drake.cli import main
from ortho_drake.config.scenario import load_scenario
from ortho_drake.study.replay import local_meshcat
from ortho_drake.visual.meshcat_controls import MeshcatDistraction, MeshcatPush, MeshcatSetting
from ortho_drake.visual.visualization import ROOM_IN_WORLD


@pytest.fixture(scope="module")
def meshcat():
    return local_meshcat(port=0)  # localhost, an ephemeral port


def test_without_meshcat_nothing_is_built(meshcat):
    s = load_scenario(scenario_text="{setting: shared}")

    def meshcat_systems(trial):
        return {type(system).__name__ for system in trial.diagram.GetSystems()
                if "meshcat" in type(system).__name__.lower() + system.get_name().lower()}

    assert meshcat_systems(build_trial(s)) == set()
    assert {"MeshcatVisualizer", "SceneOverlay"} <= meshcat_systems(build_trial(s, meshcat=meshcat))


def test_scene_in_meshcat_follows_the_simulation(meshcat):
    s = load_scenario(scenario_text="{setting: shared, protocol: {distraction_duration: 0.0}}")
    trial = build_trial(s, meshcat=meshcat)
    simulator = Simulator(trial.diagram)
    simulator.AdvanceTo(1.5)
    context = simulator.get_context()
    trial.diagram.ForcedPublish(context)  # draw exactly this state
    for path in ("/ortho/bone", "/ortho/path", "/ortho/hole", "/ortho/room/haptic_device",
                 "/ortho/room/display", "/ortho/room/ar/vertebra", "/ortho/room/ar/path",
                 "/ortho/room/ar/drill", "/ortho/room/gaze/point", "/ortho/room/bars/w",
                 "/ortho/room/bars/alpha", "/ortho/room/bars/depth", "/drake/visualizer"):
        assert meshcat.HasPath(path), path
    station = trial.subsystem("station")
    station_context = station.GetMyContextFromRoot(context)
    x_Th = station.GetOutputPort("omega.x_Th").Eval(station_context)
    front = station.GetOutputPort("truth.front").Eval(station_context)[0]
    assert x_Th[2] > 5e-4 and front > 2e-5  # the handle and the drill have moved
    # The AR drill and the handle are drawn where the handle is, in the room frame R: the
    # registered AR scene's origin moved by x_Th (the task frame T_h has the axes of H).
    X_RTh = trial.station.geometry.X_RTh
    expected = X_RTh.GetAsMatrix4().copy()
    expected[:3, 3] = X_RTh @ x_Th
    for path in ("/ortho/room/ar/drill", "/ortho/room/handle"):
        np.testing.assert_allclose(_packed_transform(meshcat, path), expected, atol=1e-12)
    # The hole is a unit cylinder scaled to the depth cut, centred half way down the plan.
    X_hole = _packed_transform(meshcat, "/ortho/hole")
    np.testing.assert_allclose(X_hole[:3, 3], trial.station.geometry.X_WT @ [0, 0, front / 2],
                               atol=1e-12)
    # The plant's drill, and the gaze point where the pipeline cast it.
    plant = trial.station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    drill = plant.GetBodyByName("drill")
    X_WD = plant.EvalBodyPoseInWorld(plant_context, drill).GetAsMatrix4()
    assert np.linalg.norm(X_WD[:3, 3]) > 0.1  # a real pose, not the identity
    np.testing.assert_allclose(_packed_transform(
        meshcat, f"/drake/visualizer/ur5_drill/{drill.name()}"), X_WD, atol=1e-12)
    pipeline = trial.subsystem("controller").GetSubsystemByName("attention")
    gaze = pipeline.GetOutputPort("gaze").Eval(pipeline.GetMyContextFromRoot(context))
    assert gaze[1] == 1.0  # a valid sample at 1.5 s with the surgeon attending
    X_point = _packed_transform(meshcat, "/ortho/room/gaze/point")
    np.testing.assert_allclose(X_point[:3, 3], gaze[3:6], atol=1e-12)
    # /ortho/room is the room frame R placed in the world like the robot's scene.
    np.testing.assert_allclose(_packed_transform(meshcat, "/ortho/room"),
                               ROOM_IN_WORLD.GetAsMatrix4(), atol=1e-12)


def test_live_simulate_prints_the_url_and_keeps_real_time(tmp_path, capsys):
    import time

    t0 = time.perf_counter()
    rc = main(["simulate", "--setting", "shared", "--meshcat", "--out", str(tmp_path),
               "--scenario_text", "{protocol: {duration: 1.0, distraction_duration: 0.0}}"])
    wall = time.perf_counter() - t0
    assert rc == 0
    out = capsys.readouterr().out
    assert "Meshcat: http://localhost:" in out and "start distraction" in out
    assert wall >= 1.0  # paced at real time, not faster
    logs = np.load(tmp_path / "trial.npz")
    assert logs["t"][-1] == pytest.approx(1.0, abs=0.011)


def test_record_writes_an_offline_replay_that_chromium_renders(tmp_path, capfd):
    html = tmp_path / "replay.html"
    rc = main(["simulate", "--setting", "robot", "--record", str(html), "--out", str(tmp_path),
               "--scenario_text", "{protocol: {duration: 1.0, distraction_duration: 0.0}}"])
    assert rc == 0
    # A recording only: no Meshcat URL is announced for a page nobody is meant to open.
    printed = capfd.readouterr()
    assert "listening" not in printed.out + printed.err and f"replay: {html}" in printed.out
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
    # The view opens on the surgical site: the white drill (bright and neutral; the background
    # is bluish grey, b - r ~ 0.05) and the translucent vertebra (warm over the background:
    # r - b ~ 0.1) take a good part of the frame. (The old whole-room view had no vertebra
    # pixels at all by this measure.)
    white = (r > 0.8) & (np.abs(b - r) < 0.015) & (np.abs(g - r) < 0.015)
    bone = (r > 0.5) & (g > 0.48) & (r - b > 0.06) & (r - b < 0.16) & (r - g < 0.07)
    assert white.sum() > 20 and bone.mean() > 0.015


def test_the_camera_opens_on_the_surgical_site():
    from ortho_drake.patient.geometry import task_geometry
    from ortho_drake.visual.visualization import camera_view

    geometry = task_geometry(load_scenario())
    target, camera = camera_view(geometry)
    entry = geometry.X_WT.translation()
    assert np.linalg.norm(target - entry) < 0.03  # looking at the hole
    assert 0.05 < np.linalg.norm(camera - target) < 0.15  # close enough to fill the view
    assert camera[2] > target[2]  # from above the site, not from under the table


def _packed_transform(meshcat, path: str) -> np.ndarray:
    """The 4x4 pose Meshcat holds for ``path`` (relative to its parent path), decoded from the
    message Meshcat would send a browser."""
    message = msgpack.unpackb(meshcat._GetPackedTransform(path))
    return np.asarray(message["matrix"]).reshape(4, 4).T  # sent column-major


def _click(meshcat, button: str) -> None:
    """What the browser sends when a button is clicked."""
    meshcat._InjectWebsocketMessage(msgpack.packb({"type": "button", "name": button}))


def test_browser_buttons_start_and_end_a_distraction_and_switch_setting(meshcat):
    s = load_scenario(scenario_text="{setting: robot}")
    trial = build_trial(s, meshcat=meshcat, interactive=True)
    simulator = Simulator(trial.diagram)
    context = simulator.get_context()
    controller, participant = trial.subsystem("controller"), trial.subsystem("participant")

    def inputs():
        return (controller.GetOutputPort("safety.w").Eval(
                    controller.GetMyContextFromRoot(context))[0],
                participant.GetOutputPort("attending").Eval(
                    participant.GetMyContextFromRoot(context))[0])

    simulator.AdvanceTo(0.1)
    assert inputs() == (1.0, 1.0)  # robot, attending: no protocol distraction in the browser
    _click(meshcat, "setting: human")
    _click(meshcat, MeshcatDistraction.START)
    simulator.AdvanceTo(0.2)
    assert inputs() == (0.0, 0.0)
    gaze = participant.GetSubsystemByName("surgeon_gaze")  # the simulated gaze looks away too
    assert gaze.GetInputPort("distracted").Eval(gaze.GetMyContextFromRoot(context))[0] == 1.0
    _click(meshcat, MeshcatDistraction.END)
    _click(meshcat, "setting: shared")
    simulator.AdvanceTo(0.3)
    pipeline = controller.GetSubsystemByName("attention")
    w_shared = pipeline.GetOutputPort("w").Eval(pipeline.GetMyContextFromRoot(context))[0]
    assert inputs() == (w_shared, 1.0)
    # The logs hold the browser's distraction (its metrics work on it) and the settings used.
    logs = read_logs(trial.loggers, context)
    distracted = logs["attending"][:, 0] == 0.0
    assert 0.08 <= np.ptp(logs["t"][distracted]) <= 0.12
    assert set(logs["setting"][:, 0]) == {0.0, 1.0, 2.0}


def test_a_second_interactive_trial_on_the_same_meshcat_gets_fresh_controls(meshcat):
    s = load_scenario(scenario_text="{setting: human}")
    build_trial(s, meshcat=meshcat, interactive=True)
    meshcat._InjectWebsocketMessage(msgpack.packb(
        {"type": "slider", "name": MeshcatPush.SLIDER, "value": 5.0}))
    assert meshcat.GetSliderValue(MeshcatPush.SLIDER) == 5.0
    build_trial(s, meshcat=meshcat, interactive=True)
    assert meshcat.GetSliderValue(MeshcatPush.SLIDER) == 0.0


def test_interactive_without_meshcat_is_refused():
    with pytest.raises(ValueError, match="interactive = True needs a meshcat"):
        build_trial(load_scenario(), interactive=True)


def test_meshcat_setting_refuses_an_unknown_initial_setting(meshcat):
    with pytest.raises(ValueError, match="initial setting 'drone' is not one of"):
        MeshcatSetting(meshcat, ["robot", "human"], "drone")


@pytest.mark.parametrize("safety, clicks, after", [
    ("", (0.3,), {0.0}),
    # safety.period 20 ms, longer than the buttons' 10 ms poll: a click seen at a poll between
    # the supervisor's ticks, then one seen on a tick (the button then polls every 20 ms); 60 ms
    # on, the feed may still be restarting (limited).
    ("safety: {period: 0.02}, ", (0.3005, 0.7105), {0.0, 1.0})])
def test_the_reset_button_clears_a_latched_safe_state(meshcat, safety, clicks, after):
    """A sensor dropout latches the safe state in a live run; the browser's "reset safety"
    clears it once the stream is back, whatever the click's phase against the supervisor."""
    from ortho_drake.visual.meshcat_controls import MeshcatReset

    s = load_scenario(scenario_text=f"{{setting: robot, {safety}faults: ["
                                    "{kind: ft_dropout, start: 0.05, duration: 0.1}, "
                                    "{kind: ft_dropout, start: 0.45, duration: 0.1}]}")
    trial = build_trial(s, meshcat=meshcat, interactive=True)
    simulator = Simulator(trial.diagram)
    controller = trial.subsystem("controller")

    def mode():
        context = controller.GetMyContextFromRoot(simulator.get_context())
        return controller.GetOutputPort("safety.mode").Eval(context)[0]

    for click in clicks:
        simulator.AdvanceTo(click)
        assert mode() == 3.0  # latched after the stream came back
        _click(meshcat, MeshcatReset.BUTTON)
        simulator.AdvanceTo(click + 0.06)
        assert mode() in after, click
