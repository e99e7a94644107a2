"""The simulated user study: population, metrics, the paper's ordering, reproducibility,
figures, bad input."""

import csv
import shutil
from pathlib import Path

import matplotlib.colors
import numpy as np
import pytest
from conftest import SHORT

from ortho_drake.analysis.metrics import trial_metrics
from ortho_drake.analysis.plots import metrics_figure, overview_figure
from ortho_drake.cli import main
from ortho_drake.config.scenario import ScenarioError, dump_scenario, load_scenario
from ortho_drake.study.population import SETTINGS, participant, setting_order, trial_scenario
from ortho_drake.study.replay import write_replay
from ortho_drake.study.results import ResultsTable
from ortho_drake.study.study import StudyError, run_study, run_trials, summarize


def test_participants_are_seeded_and_differ():
    s = load_scenario()
    a, b = participant(s, 0), participant(s, 1)
    assert participant(s, 0).hand.preferred_speed == a.hand.preferred_speed
    assert a.hand.preferred_speed != b.hand.preferred_speed
    assert a.gaze.disengagement != b.gaze.disengagement
    for i in range(20):
        p = participant(s, i)
        sp = s.population.preferred_speed
        assert sp.lo <= p.hand.preferred_speed <= sp.hi
        assert sorted(setting_order(s, i)) == sorted(SETTINGS)
    assert len({tuple(setting_order(s, i)) for i in range(20)}) > 1  # randomized orders
    seeds = {trial_scenario(s, i, k).seed for i in range(3) for k in SETTINGS}
    assert len(seeds) == 9


def test_metrics_on_known_signals():
    t = np.arange(0, 10.0001, 0.01)
    attending = np.where((t >= 2) & (t < 4), 0.0, 1.0)[:, None]
    p = np.zeros((len(t), 3))
    p[:, 2] = 0.001 * t  # 1 mm/s along the axis
    logs = {"t": t, "attending": attending, "p_tip_T": p,
            "f_hand_Th": np.tile([0.0, 3.0, 4.0], (len(t), 1)), "completion_time": np.array([5.0]),
            "lateral_offset": np.full((len(t), 1), 2e-4), "thrust": np.full((len(t), 1), 6.0)}
    m = trial_metrics(logs)
    assert m["distraction_displacement_m"] == pytest.approx(0.002 - 0.00001, rel=1e-3)
    assert m["distraction_path_m"] == pytest.approx(m["distraction_displacement_m"])
    assert m["distraction_std_m"] == pytest.approx(0.002 / np.sqrt(12), rel=0.02)
    assert m["impulse_Ns"] == pytest.approx(5.0 * 5.0, rel=0.01)  # |f| = 5 N until 5 s
    assert (m["completion_time_s"], m["max_lateral_m"], m["peak_thrust_N"]) == (5.0, 2e-4, 6.0)


@pytest.fixture(scope="module")
def paper_study(tmp_path_factory):
    """The default study: the paper's parameters, default population, 3 participants."""
    out = tmp_path_factory.mktemp("study")
    s = load_scenario()
    rows = run_trials(s, 3, out, workers=2).rows
    return s, rows, out


def test_default_study_reproduces_the_papers_ordering(paper_study):
    _, rows, _ = paper_study
    summary = summarize(rows)
    mean = {k: {m: v["mean"] for m, v in summary["settings"][k].items()} for k in SETTINGS}
    # Margins found (seed 0): movement in distraction shared 0.12 mm vs robot 6.4 mm (x54),
    # SD 0.027 vs 1.83 mm (x69); impulse shared 26 vs human 368 N*s (x14). The test asks for
    # factors 2, 2 and 1.5, so it fails if the attention model stops doing its job.
    assert mean["shared"]["distraction_displacement_m"] * 2 < \
        mean["robot"]["distraction_displacement_m"]
    assert mean["shared"]["distraction_std_m"] * 2 < mean["robot"]["distraction_std_m"]
    assert mean["shared"]["impulse_Ns"] * 1.5 < mean["human"]["impulse_Ns"]
    # Every participant shows it, not only the means.
    by = {(r["participant"], r["setting"]): r for r in rows}
    for p in range(3):
        assert by[p, "shared"]["distraction_displacement_m"] < \
            by[p, "robot"]["distraction_displacement_m"]
        assert by[p, "shared"]["impulse_Ns"] < by[p, "human"]["impulse_Ns"]
    for r in rows:
        assert r["completion_time_s"] < 120.0  # every hole finished


def test_no_safety_rule_fires_in_the_default_study(paper_study):
    """The supervisor passes every command unchanged while no rule fires, and none does in
    the default study: so it costs the shared setting nothing (the README's table is the same
    with it as without)."""
    s, rows, out = paper_study
    for r in rows:
        with np.load(out / "trials" / f"p{r['participant']}_{r['setting']}.npz") as logs:
            assert logs["safety_mode"].max() == 0.0, (r["participant"], r["setting"])
            assert not logs["safety_reasons"].any()
            assert logs["depth"].max() < s.protocol.target_depth + s.safety.depth_margin


def test_without_attention_the_distraction_movement_comes_back(paper_study):
    s, rows, out = paper_study
    # Participant 0 only: one more full trial is enough to show it and keeps CI short.
    forced = run_trials(s, 1, out / "forced", workers=1, force_w1=True,
                        settings=("shared",)).rows
    by = {(r["participant"], r["setting"]): r for r in rows}
    for r in forced:
        p = r["participant"]
        assert r["distraction_displacement_m"] > 3 * by[p, "shared"]["distraction_displacement_m"]
        assert r["distraction_displacement_m"] == pytest.approx(
            by[p, "robot"]["distraction_displacement_m"], rel=0.3)


def _table(path: Path) -> list[dict]:
    """trials.csv without the wall time (the one column that depends on the machine)."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in csv.DictReader(f)]


def test_a_local_cluster_writes_what_the_serial_run_writes(short_serial, tmp_path):
    serial = short_serial
    _, batch = run_study(load_scenario(scenario_text=SHORT), 1, tmp_path, workers=2)
    assert batch.ran == 3 and batch.skipped == 0
    files = sorted(p.relative_to(serial) for p in serial.rglob("*") if p.is_file())
    assert Path("trials.csv") in files and Path("summary.json") in files
    assert len([f for f in files if f.suffix == ".npz"]) == 3
    for f in files:
        if f.name == "trials.csv":
            assert _table(serial / f) == _table(tmp_path / f)
        else:
            assert (serial / f).read_bytes() == (tmp_path / f).read_bytes(), f


def test_figures_have_units_legends_and_shaded_phases_and_a_replay_is_written(short_serial,
                                                                             tmp_path):
    s = load_scenario(scenario_text=SHORT)
    shutil.copytree(short_serial, tmp_path, dirs_exist_ok=True)
    _, batch = run_study(s, 1, tmp_path, workers=2, replay="0:shared")
    assert batch.ran == 0  # the trials were found done in the folder: only the replay runs
    html = (tmp_path / "replay_p0_shared.html").read_text()
    assert "animation" in html and len(html) > 100_000
    # The replay shows the study's trial: drawing it changes no simulated value.
    replayed = write_replay(trial_scenario(s, 0, "shared"), tmp_path / "again.html")
    with np.load(tmp_path / "trials" / "p0_shared.npz") as logs:
        np.testing.assert_array_equal(replayed["p_tip_T"], logs["p_tip_T"])
        np.testing.assert_array_equal(replayed["w"], logs["w"])
    rows = list(ResultsTable(tmp_path, dump_scenario(s)).rows.values())
    fig = metrics_figure(rows, tmp_path / "m.png")
    # Every metric of the table in a panel of its own, on its own scale, coloured by setting.
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == [
        "drill movement in distraction (mm)", "SD of drill position in distraction (mm)",
        "drill path length in distraction (mm)", "impulse of the participant (N·s)",
        "completion time (s)", "max lateral deviation (mm)", "peak thrust (N)"]
    from ortho_drake.analysis.metrics import METRICS
    from ortho_drake.analysis.plots import COLORS, METRIC_PANELS

    assert {key for key, _, _ in METRIC_PANELS} == set(METRICS)
    impulse = panels[3]
    bars = impulse.patches
    assert [b.get_facecolor()[:3] for b in bars] == [
        matplotlib.colors.to_rgb(COLORS[s]) for s in SETTINGS]
    # Every bar carries its value, so a bar too small to see at its panel's scale (the robot's
    # impulse beside the human's) still reads.
    robot_impulse = next(r["impulse_Ns"] for r in rows if r["setting"] == "robot")
    assert [t.get_text() for t in impulse.texts][0] == f"{robot_impulse:.3g}"
    legend = [t.get_text() for ax in fig.axes if ax.get_legend() for t in
              ax.get_legend().get_texts()]
    assert legend == ["robot (w = 1): mean ± SD", "human (w = 0): mean ± SD",
                      "shared (attention): mean ± SD", "one participant"]
    with np.load(tmp_path / "trials" / "p0_shared.npz") as logs:
        fig = overview_figure(dict(logs), tmp_path / "o.png", "t")
    a1, a2, a3 = fig.axes
    assert "(N)" in a1.get_ylabel() and "(mm/s)" in a2.get_ylabel() and a3.get_xlabel()
    legend = [t.get_text() for t in a3.get_legend().get_texts()]
    assert {"w", "distraction", "gaze on surgery objects"} <= set(legend)
    red = [p for p in a1.patches if p.get_facecolor()[0] == 1.0 and p.get_facecolor()[1] == 0]
    assert red  # the distraction phase is shaded
    for name in ("fig_metrics.png", "fig_overview.png"):
        assert (tmp_path / name).stat().st_size > 20_000


def test_bad_study_input_is_refused(tmp_path, capsys):
    s = load_scenario(scenario_text=SHORT)
    with pytest.raises(StudyError, match="participants = 0: the study needs at least 1"):
        run_trials(s, 0, tmp_path)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(StudyError, match=f"output folder '{blocker}/out' is not writable"):
        run_trials(s, 1, blocker / "out")
    assert main(["study", "-n", "0", "--out", str(tmp_path / "x")]) == 2
    assert "participants = 0" in capsys.readouterr().err
    with pytest.raises(ScenarioError, match="distraction_duration = 150.0 s is not shorter"):
        load_scenario(scenario_text="{protocol: {distraction_duration: 150.0}}")
    assert main(["study", "--scenario_text", "{protocol: {distraction_duration: 150.0}}"]) == 2
    for replay, message in (("shared", "expected PARTICIPANT:SETTING"),
                            ("3:shared", "replay participant = 3: the study has participants 0..2"),
                            ("0:drone", "replay setting = 'drone': must be one of")):
        with pytest.raises(StudyError, match=message):
            run_study(s, 3, tmp_path / "r", replay=replay)
    assert main(["study", "--replay", "0:drone", "--out", str(tmp_path / "y")]) == 2
    assert "replay setting = 'drone'" in capsys.readouterr().err


@pytest.mark.parametrize("option", [["--meshcat"], ["--record", "x.html"],
                                    ["--graphviz", "g.dot"], ["--setting", "robot"]])
def test_study_refuses_the_single_run_options_instead_of_ignoring_them(option, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["study", *option])
    assert stopped.value.code == 2
    assert f"unrecognized arguments: {' '.join(option)}" in capsys.readouterr().err
