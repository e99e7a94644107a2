"""The shared setting: w from the simulated surgeon's gaze drives the whole loop."""

import numpy as np
import pytest

from ortho_drake.builders.trial import run_trial
from ortho_drake.cli import main
from ortho_drake.config.scenario import load_scenario

START, LENGTH = 10.0, 20.0


@pytest.fixture(scope="module")
def shared():
    # Feeds tripled (v_drill 3 mm/s, hand 3 mm/s of handle) to keep the hole short in CI; no
    # off-task glances, whose random timing would blur the response to the distraction that
    # these tests time (a glance right after the distraction ends delays w by ~1 s).
    s = load_scenario(scenario_text=(
        "{setting: shared, haptic: {v_drill: 0.003}, hand: {preferred_speed: 0.003}, "
        "gaze: {offtask_glance_rate: 0.0}, "
        f"protocol: {{distraction_onset: time, distraction_start: {START}, "
        f"distraction_duration: {LENGTH}}}}}"))
    logs, summary = run_trial(s)
    return s, logs, summary


def test_w_follows_the_distraction_within_the_window_and_filter_time(shared):
    s, logs, _ = shared
    t, w = logs["t"], logs["w"][:, 0]
    # Bound: the window T, the EMA settling (3 time constants) and ~1 s for the gaze to move
    # over (the fixation in progress ends, the saccade, the first samples on the display).
    bound = s.attention.T + 3 * s.attention.ema_time + 1.0
    assert np.max(w[(t > START - 3.0) & (t < START)]) > 0.9  # attending before
    low = t[(t > START) & (w < 0.1)]
    assert low.size and low[0] - START <= bound
    end = START + LENGTH
    high = t[(t > end) & (w > 0.9)]
    assert high.size and high[0] - end <= bound


def test_distracted_drill_moves_less_than_a_quarter_of_robot_control(shared):
    s, logs, summary = shared
    t, depth = logs["t"], logs["depth"][:, 0]
    during = (t >= START) & (t <= START + LENGTH)
    advance = depth[during][-1] - depth[during][0]
    # Full robot control advances at the design speed (tests/test_station.py checks it).
    robot = s.haptic.v_drill / s.map.k_scale * LENGTH
    assert advance < robot / 4
    assert summary["depth_reached_m"] >= s.protocol.target_depth - 1e-4  # the hole is finished


def test_cli_runs_the_shared_setting(tmp_path, capsys):
    rc = main(["simulate", "--setting", "shared", "--out", str(tmp_path), "--scenario_text",
               "{protocol: {duration: 1.0, distraction_duration: 0.0}}"])
    assert rc == 0
    logs = np.load(tmp_path / "trial.npz")
    assert {"w", "alpha", "classified", "gaze_truth"} <= set(logs.files)


def test_recorded_gaze_replays_through_the_whole_loop(tmp_path):
    from ortho_drake.builders.attention_pipeline import run_gaze_only
    from ortho_drake.systems.station.gaze_replay import write_gaze_csv

    s = load_scenario(scenario_text="{protocol: {distraction_duration: 0.0}}")
    recorded = run_gaze_only(s, 3.0)["sample"]
    path = tmp_path / "gaze.csv"
    write_gaze_csv(path, recorded)
    s = load_scenario(scenario_text=f"{{setting: shared, gaze_replay: '{path}', protocol: "
                                    "{duration: 3.0, distraction_duration: 0.0}}")
    logs, _ = run_trial(s)
    assert "gaze_truth" not in logs  # replayed: no simulated ground truth
    stamps = np.unique(logs["classified"][:, 0])
    assert set(np.round(stamps[stamps >= 0], 9)) <= set(np.round(recorded[:, 0], 9))
    # The loop's attention is the pipeline's on those samples (the handle barely moves in 3 s,
    # so the AR drill is where the offline run has it), and attending gaze raised it.
    offline = run_gaze_only(s, 3.0, samples=recorded)
    assert logs["w"][-1, 0] == pytest.approx(offline["w"][-1, 0], abs=0.02)
    assert logs["alpha"][-1, 0] > 0.3
