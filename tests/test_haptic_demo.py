"""The haptic demo Diagram end to end: determinism, the CLI, the logs it writes."""

import json

import numpy as np
import pytest

from ortho_drake.builders.haptic_demo import build_haptic_demo, simulate_demo
from ortho_drake.cli import main
from ortho_drake.config.scenario import load_scenario

SHORT = "{setting: schedule, demo: {duration: 3.0, w_times: [0.0, 1.5], w_values: [1.0, 0.0]}}"


def test_same_scenario_and_seed_give_identical_logs():
    s = load_scenario(scenario_text=SHORT)
    a = simulate_demo(build_haptic_demo(s), s, 3.0)
    b = simulate_demo(build_haptic_demo(s), s, 3.0)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    s.seed = 1  # the tremor is the random part: another seed, another tremor
    c = simulate_demo(build_haptic_demo(s), s, 3.0)
    assert not np.array_equal(a["f_hand_Th"], c["f_hand_Th"])


def test_w_schedule_switches_the_controller():
    s = load_scenario(scenario_text=SHORT + "")
    logs = simulate_demo(build_haptic_demo(s), s, 3.0)
    t, w = logs["t"], logs["w"][:, 0]
    assert np.all(w[t < 1.5] == 1.0) and np.all(w[t >= 1.5] == 0.0)
    # At w = 1 the controller adds the drilling force, at w = 0 it does not.
    assert np.all(logs["f_add_Th"][t >= 1.6, 2] == 0.0)


def test_cli_simulate_writes_logs_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    graph = tmp_path / "diagram.dot"
    rc = main(["haptic-demo", "--scenario_text", "{demo: {duration: 1.0}}", "--out", str(out),
               "--graphviz", str(graph), "--run"])  # --run: the wiring, then the run
    assert rc == 0
    printed = capsys.readouterr().out
    assert "handle_travel_m" in printed
    logs = np.load(out / "haptic_demo.npz")
    assert logs["t"][-1] == pytest.approx(1.0)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["duration_s"] == pytest.approx(1.0)
    wiring = graph.read_text()
    assert all(name in wiring for name in ("omega", "controller", "participant", "thrust"))


def test_cli_reports_scenario_errors_with_the_field(capsys):
    rc = main(["haptic-demo", "--scenario_text", "{attention: {alpha0: 0.95}}"])
    assert rc == 2
    assert "attention.alpha0 = 0.95" in capsys.readouterr().err
    rc = main(["simulate", "--setting", "robotic"])
    assert rc == 2
    assert "setting = 'robotic'" in capsys.readouterr().err
