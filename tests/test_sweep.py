"""Parameter sweeps: specs checked before any simulation, a small sweep end to end (the table,
the summary, the figure, the physics along the varied field), extended by a rerun."""

import csv
import json

import numpy as np
import pytest
from conftest import SHORT

import ortho_drake.study.batch as batch
from ortho_drake.cli import main
from ortho_drake.config.scenario import ScenarioError, load_scenario, with_overrides
from ortho_drake.study.population import DRAWN
from ortho_drake.study.sweep import SweepError, load_spec, parse_vary, sweep_jobs


def test_overrides_set_dotted_fields_and_are_checked():
    s = load_scenario()
    t = with_overrides(s, {"attention.alpha0": 0.2, "haptic.v_drill": 0.002})
    assert (t.attention.alpha0, t.haptic.v_drill) == (0.2, 0.002)
    assert s.attention.alpha0 == 0.1  # the base is not changed
    for overrides, message in (
            ({"attention.alpha00": 1.0},
             r"attention.alpha00: unknown key \(did you mean 'alpha0'\? known: \['T', "),
            ({"attention": 1.0}, r"attention: a section, not a field \(its fields: \['T', "),
            ({"attention.alpha0": -1.0}, r"attention.alpha0 = -1.0: must be >= 0.0"),
            ({"attention.alpha0": "x"}, r"attention.alpha0 = 'x': expected a number")):
        with pytest.raises(ScenarioError, match=message):
            with_overrides(s, overrides)


def test_specs_combine_a_grid_points_and_vary(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text("grid: {attention.alpha0: [0.05, 0.1]}\n"
                    "points: [{haptic.k_z_max: 400.0}, {haptic.k_z_max: 800.0}]\n"
                    "participants: 4\nsettings: [shared, robot]\n")
    spec = load_spec(path, ["attention.T=1,2.5"])
    assert spec.fields == ("haptic.k_z_max", "attention.alpha0", "attention.T")
    assert len(spec.points) == 2 * 2 * 2
    assert spec.points[0] == {"haptic.k_z_max": 400.0, "attention.alpha0": 0.05,
                              "attention.T": 1}
    assert (spec.participants, spec.settings) == (4, ("robot", "shared"))  # study order
    assert load_spec(path, participants=2, settings=("human",)).participants == 2
    assert parse_vary("gaze_replay=a.csv,b.csv") == ("gaze_replay", ["a.csv", "b.csv"])
    jobs = sweep_jobs(load_scenario(), load_spec(None, ["attention.alpha0=0.05,0.2"], 2,
                                                 ("shared",)))
    assert len(jobs) == 4 and len({job.key for job in jobs}) == 4
    assert dict(jobs[0].labels) == {"attention.alpha0": 0.05, "participant": 0,
                                    "setting": "shared", "order": dict(jobs[0].labels)["order"]}


@pytest.mark.parametrize("spec, vary, message", [
    ("grid: {attention.alpha0: 0.1}", [], r"grid.attention.alpha0 = 0.1: expected a non-empty "
                                          "list"),
    ("grid: {attention.alpha0: [0.1, 0.1]}", [], r"value 0.1 is listed twice"),
    ("gird: {attention.alpha0: [0.1]}", [], r"unknown key 'gird' \(known: \['grid', "),
    ("points: [{haptic.D: 1.0}, {haptic.k_x: 1.0}]", [], r"points\[1\] sets \['haptic.k_x'\], "
                                                         r"points\[0\] \['haptic.D'\]"),
    ("{}", [], "nothing to vary"),
    ("grid: {attention.T: [1.0]}", ["attention.T=2"], "attention.T is varied twice"),
    ("participants: 0\ngrid: {attention.T: [1.0]}", [], "participants = 0: must be an integer"),
    ("settings: [robotic]\ngrid: {attention.T: [1.0]}", [], "'robotic' is not one of"),
    ("grid: {hand.preferred_speed: [0.001]}", [], r"hand.preferred_speed is drawn for each "
                                                  r"participant from population.preferred_speed"),
    ("grid: {setting: [robot]}", [], "setting is not a field to vary"),
    ("grid: {seed: [1, 2]}", [], "seed: every participant's trials have their own seeds"),
    ("grid: {hardware.ur5.driver: [lcm]}", [], "the hardware section cannot be varied"),
    ("grid: [1, 2]", [], r"grid = \[1, 2\]: expected a mapping"),
    ("grid: {a: [1]", [], "YAML syntax error"),
    ("grid: {attention.T: [1.0]}\ngrid: {attention.T: [2.0]}", [], "key 'grid' is given twice"),
    ("{}", ["attention.alpha0"], r"--vary 'attention.alpha0': expected FIELD=V1,V2"),
    ("{}", ["attention.alpha0=0.1,"], "an empty value"),
])
def test_bad_specs_fail_before_any_simulation_with_the_rule(tmp_path, spec, vary, message,
                                                            monkeypatch):
    monkeypatch.setattr(batch, "run_job", lambda job: pytest.fail("a trial ran"))
    path = tmp_path / "spec.yaml"
    path.write_text(spec)
    with pytest.raises(SweepError, match=message):
        load_spec(path, vary)


def test_a_field_varied_twice_names_where_it_was_varied_first(tmp_path):
    with pytest.raises(SweepError, match=r"attention.T is varied twice \(also in --vary "
                                         r"'attention.T=1'\)"):
        load_spec(None, ["attention.T=1", "attention.T=2"])
    path = tmp_path / "spec.yaml"
    path.write_text("grid: {attention.T: [1.0]}")
    with pytest.raises(SweepError, match=r"\(also in sweep spec '.*spec.yaml''s grid\)"):
        load_spec(path, ["attention.T=2"])


@pytest.mark.parametrize("vary, message", [
    ("attention.alpha00=0.1", r"sweep point 0 \(attention.alpha00 = 0.1\): attention.alpha00: "
                              r"unknown key"),
    ("attention.alpha0=0.1,1.5", r"sweep point 1 \(attention.alpha0 = 1.5\): attention.alpha0 "
                                 r"= 1.5: must be <= 1.0"),
    ("haptic.v_drill=fast", r"haptic.v_drill = 'fast': expected a number"),
])
def test_bad_points_name_the_point_the_field_and_the_rule(vary, message, tmp_path, capsys,
                                                          monkeypatch):
    monkeypatch.setattr(batch, "run_job", lambda job: pytest.fail("a trial ran"))
    with pytest.raises(ScenarioError, match=message):
        sweep_jobs(load_scenario(), load_spec(None, [vary]))
    assert main(["sweep", "--vary", vary, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "sweep point" in capsys.readouterr().err
    assert not (tmp_path / "o" / "trials.csv").exists()


def test_the_population_draws_are_the_fields_a_sweep_refuses():
    s = load_scenario()
    for field in DRAWN:  # every drawn field is a real scenario field
        section, name = field.split(".")
        assert hasattr(getattr(s, section), name) and hasattr(s.population, name)


def test_a_sweep_runs_writes_a_tidy_table_and_resumes_when_extended(tmp_path, capsys):
    out = tmp_path / "sweep"
    common = ["sweep", "--settings", "robot", "-n", "1", "--workers", "1", "--quiet",
              "--out", str(out), "--scenario_text", SHORT]
    assert main([*common, "--vary", "haptic.v_drill=0.003,0.004"]) == 0
    printed = capsys.readouterr().out
    assert "completion time (s)" in printed and "2 run now, 0 already in" in printed
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["haptic.v_drill"] for r in rows] == ["0.003", "0.004"]
    for column in ("key", "version", "participant", "setting", "seed", "completion_time_s",
                   "sim_time_s", "wall_s", "log"):
        assert column in rows[0]
    assert all((out / r["log"]).exists() for r in rows)
    # The override reached the trial: at w = 1 the device drives the handle down at v_drill
    # (its median speed over the hole within 20 %), so the faster point finishes sooner.
    for r in rows:
        with np.load(out / r["log"]) as logs:
            drilling = (logs["t"] > 0.3) & (logs["t"] < float(r["completion_time_s"]))
            v = np.median(logs["xdot_Th"][drilling, 2])
        assert v == pytest.approx(float(r["haptic.v_drill"]), rel=0.2)
    assert float(rows[1]["completion_time_s"]) < float(rows[0]["completion_time_s"])
    assert (out / "fig_sweep_haptic.v_drill.png").stat().st_size > 20_000
    summary = json.loads((out / "sweep_summary.json").read_text())
    assert [p["point"] for p in summary["points"]] == [{"haptic.v_drill": 0.003},
                                                       {"haptic.v_drill": 0.004}]
    # Extended by one value: only the new point runs.
    assert main([*common, "--vary", "haptic.v_drill=0.003,0.004,0.005"]) == 0
    assert "3 (1 run now, 2 already in" in capsys.readouterr().out
    with open(out / "trials.csv", newline="") as f:
        again = list(csv.DictReader(f))
    assert again[:2] == rows and len(again) == 3
