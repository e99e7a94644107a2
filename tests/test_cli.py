"""The command line as a user meets it: every mistake is exit code 2 and a message naming the
field or file, the row and the rule, with no traceback, before any simulation; progress."""

import sys
from pathlib import Path

import numpy as np
import pytest

from ortho_drake.cli import main

HEADER = ("timestamp,valid,head_px,head_py,head_pz,head_qw,head_qx,head_qy,head_qz,"
          "origin_x,origin_y,origin_z,dir_x,dir_y,dir_z")
ROW = "0.0,1,0,-0.5,1.45,1,0,0,0,0,0,0,0,0.8,-0.6"


@pytest.fixture
def no_simulation(monkeypatch):
    """Fails the test if anything is simulated, by whichever path: Drake's Simulator itself
    refuses to initialize or advance."""
    from pydrake.systems.analysis import Simulator

    def refuse(*args, **kwargs):
        raise AssertionError("simulated before the mistake was reported")

    monkeypatch.setattr(Simulator, "Initialize", refuse)
    monkeypatch.setattr(Simulator, "AdvanceTo", refuse)


def test_no_simulation_stops_every_path_to_a_simulation(no_simulation, tmp_path):
    from ortho_drake.builders.attention_pipeline import run_gaze_only
    from ortho_drake.config.scenario import load_scenario

    with pytest.raises(AssertionError, match="simulated before the mistake"):
        run_gaze_only(load_scenario(), 0.01)
    with pytest.raises(AssertionError, match="simulated before the mistake"):
        main(["simulate", "--quiet", "--out", str(tmp_path)])


def _csv(tmp_path, *rows: str) -> str:
    path = tmp_path / f"gaze_{len(list(tmp_path.glob('gaze_*.csv')))}.csv"
    path.write_text("\n".join((HEADER, *rows)) + "\n")
    return str(path)


# The rows of the README's "Errors" table: arguments -> what the message must say.
def _cases(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    return {
        "yaml syntax": (["simulate", "--scenario_text", "{haptic: {k_x: [1, 2}"],
                        "scenario text: YAML syntax error at line 1, column"),
        "unknown key": (["simulate", "--scenario_text", "{haptic: {kx: 1}}"],
                        "haptic.kx: unknown key"),
        "out of range": (["simulate", "--scenario_text", "{haptic: {k_x: -1}}"],
                         "haptic.k_x = -1.0: must be >= 0.0 (N/m)"),
        "missing scenario file": (["simulate", "--scenario_file", str(tmp_path / "nope.yaml"),
                                   "--scenario_name", "x"], "nope.yaml': no such file"),
        "scenario file is a folder": (["simulate", "--scenario_file", str(tmp_path),
                                       "--scenario_name", "x"], "is not a file (a directory?)"),
        "name without a file": (["simulate", "--scenario_name", "human_lumbar"],
                                "scenario name 'human_lumbar' needs a scenario file"),
        "unknown scenario name": (["simulate", "--scenario_file", "diagrams/scenarios.yaml",
                                   "--scenario_name", "lumbar"],
                                  "scenario name 'lumbar' not in diagrams/scenarios.yaml"),
        "missing gaze csv": (["simulate", "--setting", "shared", "--scenario_text",
                              f"{{gaze_replay: '{tmp_path / 'no.csv'}'}}"],
                             "no.csv': no such file"),
        "nan timestamp": (["simulate", "--setting", "shared", "--scenario_text",
                           f"{{gaze_replay: '{_csv(tmp_path, 'nan' + ROW[3:])}'}}"],
                          "row 1, column 'timestamp': 'nan' is not a finite number"),
        "valid not 0 or 1": (["simulate", "--setting", "shared", "--scenario_text",
                              f"{{gaze_replay: '{_csv(tmp_path, '0.0,nan' + ROW[5:])}'}}"],
                             "row 1, column 'valid': 'nan' is not a finite number"),
        "nan eye position": (["simulate", "--setting", "shared", "--scenario_text",
                              "{gaze_replay: '" + _csv(tmp_path, ROW, ROW.replace(
                                  "0.0,1,0,-0.5", "0.1,1,nan,-0.5")) + "'}"],
                             "row 2, column 'head_px': 'nan' is not a finite number"),
        "timestamps not increasing": (["simulate", "--setting", "shared", "--scenario_text",
                                       f"{{gaze_replay: '{_csv(tmp_path, ROW, ROW)}'}}"],
                                      "row 2: timestamp 0.0 does not increase (row 1: 0.0)"),
        "replay unused by setting": (["simulate", "--setting", "robot", "--scenario_text",
                                      "{gaze_replay: example_gaze.csv}"],
                                     "setting = 'robot' does not use the gaze"),
        "unwritable --out": (["simulate", "--out", str(blocker / "out")],
                             "is a file, not a folder"),
        "unwritable --record": (["simulate", "--record", str(blocker / "r.html")],
                                "is a file, not a folder"),
        "--graphviz a folder": (["simulate", "--graphviz", str(tmp_path)],
                                "is a folder, not a file"),
        "bad setting": (["simulate", "--setting", "robotic"],
                        "setting = 'robotic': must be one of"),
        "study participants": (["study", "-n", "0", "--out", str(tmp_path / "s")],
                               "participants = 0: the study needs at least 1"),
        "study replay": (["study", "--replay", "0:drone", "--out", str(tmp_path / "s")],
                         "replay setting = 'drone': must be one of"),
        "haptic demo with gaze": (["haptic-demo", "--scenario_text",
                                   "{gaze_replay: example_gaze.csv}"],
                                  "the haptic demo has no gaze"),
        "one world, half real": (["simulate", "--scenario_text",
                                  "{hardware: {ur5: !LcmUr5Driver {}}}"],
                                 "hardware.ur5 = !LcmUr5Driver with hardware.ft = !SimFt"),
        "emulate a simulated world": (["emulate"], "emulate: the scenario's hardware.ur5 is the "
                                                   "simulated arm"),
        "omega.3 without its SDK": (["simulate", "--scenario_text",
                                     "{hardware: {omega: !OmegaSdkDriver {}}}"],
                                    "hardware.omega = !OmegaSdkDriver: the Force Dimension SDK "
                                    "cannot be loaded"),
        "unknown fault kind": (["simulate", "--scenario_text", "{faults: [{kind: ft_glitch}]}"],
                               "faults[0].kind = 'ft_glitch': must be one of"),
        "fault size out of range": (["simulate", "--scenario_text",
                                     "{faults: [{kind: ft_spike, size: 1000}]}"],
                                    "faults[0].size = 1000.0: must be <= 500.0 (N)"),
        "faults with real devices": (["simulate", "--scenario_text",
                                      "{faults: [{kind: ft_spike}], "
                                      "hardware: {gaze: !LcmGazeDriver {}}}"],
                                     "faults (1 given) with real devices (hardware)"),
        "campaign: unknown fault": (["faults", "--only", "ft_glitch"],
                                    "--only 'ft_glitch': not a campaign fault"),
        "campaign: breach past the plan": (
            ["faults", "--only", "far_cortex_20mm", "--scenario_text",
             "{protocol: {target_depth: 0.01, distraction_duration: 0.0}}"],
            "faults[0].size = 0.02 m: the far cortex must end past the entry cortex"),
        "campaign: --start": (["faults", "--start", "500"],
                              "--start = 500.0: must be in [0, protocol.duration = 120.0) s"),
        "sweep: unknown field": (["sweep", "--vary", "attention.alpha00=0.1,0.2"],
                                 "sweep point 0 (attention.alpha00 = 0.1): attention.alpha00: "
                                 "unknown key (did you mean 'alpha0'? known: ['T', 'alpha0', "
                                 "'alpha1', 'ema_time'])"),
        "sweep: value out of range": (["sweep", "--vary", "attention.alpha0=0.1,1.5"],
                                      "sweep point 1 (attention.alpha0 = 1.5): attention.alpha0 "
                                      "= 1.5: must be <= 1.0"),
        "sweep: a drawn field": (["sweep", "--vary", "hand.preferred_speed=0.001,0.002"],
                                 "hand.preferred_speed is drawn for each participant from "
                                 "population.preferred_speed; vary its mean or sd instead"),
        "sweep: bad --vary": (["sweep", "--vary", "attention.alpha0"],
                              "--vary 'attention.alpha0': expected FIELD=V1,V2,..."),
        "sweep: spec": (["sweep", "--spec", _spec(tmp_path, "gird: {attention.T: [1, 2]}")],
                        "unknown key 'gird' (known: ['grid', 'points', 'participants', "
                        "'settings'])"),
        "ct: missing file": (["simulate", "--scenario_text", "{patient: {ct: no.nii}}"],
                             "patient.ct = 'no.nii': CT 'no.nii': no such file or folder"),
        "ct: layers given too": (
            ["simulate", "--scenario_text",
             "{patient: {layers: [{name: foam, thickness: 0.04, density: 0.3}]}}"],
            "patient.layers given with patient.ct = 'phantom': the CT's density along the plan "
            "replaces the layers; set patient.ct: \"\" to drill the layers"),
        "ct: plan breaches the pedicle": (
            ["simulate", "--scenario_text", "{patient: {d_V: [0.38, 0.92, 0.0]}}"],
            "patient.ct = 'phantom': the drill breaches the cortex"),
        "fiducials: collinear": (["simulate", "--scenario_text",
                                  "{patient: {fiducials_V: [[0, 0, 0], [0.01, 0, 0], [0.02, 0, "
                                  "0]], fiducials_W: [[0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]]}}"],
                                 "patient: fiducials_V are collinear"),
        "another scenario's folder": (["study", "--out", _other_study(tmp_path)],
                                      "holds trials of another base scenario (its scenario.yaml "
                                      "differs from this run's); give another --out, or --fresh"),
        "an earlier version's folder": (["study", "--out", _keyless_study(tmp_path)],
                                        "trials.csv: not a table of trials by key (no 'key' "
                                        "column"),
    }


def _spec(tmp_path, text: str) -> str:
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    return str(path)


def _keyless_study(tmp_path) -> str:
    folder = tmp_path / "keyless_study"
    folder.mkdir()
    (folder / "trials.csv").write_text("participant,setting,seed\n0,robot,1\n")
    return str(folder)


def _other_study(tmp_path) -> str:
    from ortho_drake.config.scenario import Scenario, dump_scenario

    folder = tmp_path / "other_study"
    folder.mkdir()
    (folder / "scenario.yaml").write_text(dump_scenario(Scenario(seed=7)))  # as a study wrote
    return str(folder)


CASES = ("yaml syntax", "unknown key", "out of range", "missing scenario file",
         "scenario file is a folder", "name without a file", "unknown scenario name",
         "missing gaze csv", "nan timestamp", "valid not 0 or 1", "nan eye position",
         "timestamps not increasing", "replay unused by setting", "unwritable --out",
         "unwritable --record", "--graphviz a folder", "bad setting", "study participants",
         "study replay", "haptic demo with gaze", "one world, half real",
         "emulate a simulated world", "omega.3 without its SDK", "unknown fault kind",
         "fault size out of range", "faults with real devices", "campaign: unknown fault",
         "campaign: breach past the plan", "campaign: --start", "sweep: unknown field",
         "sweep: value out of range", "sweep: a drawn field", "sweep: bad --vary",
         "sweep: spec", "ct: missing file", "ct: layers given too",
         "ct: plan breaches the pedicle",
         "fiducials: collinear", "another scenario's folder", "an earlier version's folder")


@pytest.mark.parametrize("case", CASES)
def test_each_mistake_is_exit_2_with_a_named_message_and_no_traceback(
        case, tmp_path, capsys, no_simulation):
    argv, message = _cases(tmp_path)[case]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 2


@pytest.mark.parametrize("command", ["study", "sweep"])
def test_zero_workers_is_refused_by_study_and_sweep(command, capsys):
    with pytest.raises(SystemExit) as stopped:
        main([command, "--workers", "0", "--vary", "attention.T=1,2"][:3 if command == "study"
                                                                        else 5])
    assert stopped.value.code == 2
    assert "argument --workers: 0: must be at least 1" in capsys.readouterr().err


def test_an_unreachable_scheduler_is_named(capsys, monkeypatch, tmp_path, no_simulation):
    monkeypatch.setattr("ortho_drake.study.workers.CONNECT_TIMEOUT", 1.0)
    # Nothing listens on port 9 of the loopback: the connection is refused, nothing leaves.
    assert main(["study", "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--scheduler 'tcp://127.0.0.1:9': cannot connect to a Dask scheduler there" in err
    assert len(err.strip().splitlines()) == 1


def test_debug_shows_the_traceback(capsys, no_simulation):
    assert main(["simulate", "--debug", "--scenario_text", "{haptic: {k_x: -1}}"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and "haptic.k_x = -1.0" in err


@pytest.mark.parametrize("argv, hint", [
    (["haptic-demo", "--record", "x.html"], "haptic-demo has no --record; it is an option of "
                                            "simulate"),
    (["haptic-demo", "--meshcat"], "haptic-demo has no --meshcat; it is an option of simulate"),
    (["simulate", "--participants", "3"], "simulate has no --participants; it is an option of "
                                          "study, sweep"),
    (["simulate", "--scenario_fle", "s.yaml"], "simulate has no --scenario_fle; did you mean "
                                               "--scenario_file"),
    (["study", "--wrkers=2"], "study has no --wrkers; did you mean --workers?"),
    (["simulate", "--zzz"], "simulate has no --zzz (ortho-drake simulate --help lists its "
                            "options)"),
    (["simulate", "-n", "3"], "simulate has no -n; it is an option of study, sweep"),
    (["--quiet", "simulate"], "--quiet is an option of simulate: it goes after the command "
                              "(ortho-drake simulate --quiet ...)"),
])
def test_options_a_command_does_not_take_are_refused_with_where_they_are(argv, hint, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    given = [w for w in argv if w not in ("simulate", "study", "haptic-demo")]
    assert f"unrecognized arguments: {' '.join(given)}" in err and hint in err


def test_the_scenario_options_take_hyphens_as_the_other_options_do(no_simulation, tmp_path):
    """--scenario-file as --scenario_file (Drake's hardware_sim spelling): the same run."""
    import ortho_drake.cli as cli

    parsed = [cli._parser().parse_args(["simulate", f"--scenario{sep}file", "a.yaml",
                                        f"--scenario{sep}name", "n", f"--scenario{sep}text",
                                        "{seed: 2}"]) for sep in "_-"]
    assert vars(parsed[0]) == vars(parsed[1])
    assert parsed[1].scenario_file == Path("a.yaml") and parsed[1].scenario_text == "{seed: 2}"


def test_graphviz_alone_writes_the_wiring_and_stops(tmp_path, capsys, no_simulation):
    dot = tmp_path / "trial.dot"
    assert main(["simulate", "--graphviz", str(dot), "--out", str(tmp_path / "out")]) == 0
    assert "controller" in dot.read_text() and "station" in dot.read_text()
    assert not (tmp_path / "out").exists()  # nothing else was written
    assert f"wiring: {dot}" in capsys.readouterr().out


def test_the_shipped_scenarios_and_recording_are_found_from_any_folder(tmp_path, monkeypatch,
                                                                         capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--scenario_file", "diagrams/scenarios.yaml", "--scenario_name",
                 "human_lumbar", "--quiet", "--scenario_text",
                 "{protocol: {duration: 0.2, distraction_duration: 0.0}}"]) == 0
    assert main(["simulate", "--setting", "shared", "--quiet", "--scenario_text",
                 "{gaze_replay: example_gaze.csv, protocol: {duration: 0.2, "
                 "distraction_duration: 0.0}}"]) == 0
    assert "setting = shared" in capsys.readouterr().out


def test_a_recording_shorter_than_the_run_is_warned_about(tmp_path, capsys):
    path = _csv(tmp_path, ROW)
    assert main(["simulate", "--setting", "shared", "--quiet", "--out", str(tmp_path / "o"),
                 "--scenario_text", f"{{gaze_replay: '{path}', protocol: {{duration: 0.2, "
                                    "distraction_duration: 0.0}}"]) == 0
    err = capsys.readouterr().err
    assert "warning: the gaze recording ends at 0 s, before the run's 0.2 s" in err
    assert "attention and w keep their last values" in err


def test_simulate_shows_progress_in_simulated_time_on_a_terminal(tmp_path, capsys,
                                                                   monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["simulate", "--out", str(tmp_path), "--scenario_text",
                 "{protocol: {duration: 2.0, distraction_duration: 0.0}}"]) == 0
    err = capsys.readouterr().err
    assert "simulated:" in err and "2/2 s" in err and "elapsed" in err
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)  # a pipe or a file: quiet
    assert main(["simulate", "--out", str(tmp_path), "--scenario_text",
                 "{protocol: {duration: 1.0, distraction_duration: 0.0}}"]) == 0
    assert "simulated:" not in capsys.readouterr().err


def test_study_shows_progress_before_its_first_trial_ends(tmp_path, capsys, monkeypatch):
    from conftest import SHORT

    import ortho_drake.study.batch as batch

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    seen = []
    run_job = batch.run_job

    def spy(job):  # what stderr held when the first trial had run (serial run: in order)
        result = run_job(job)
        seen.append(capsys.readouterr().err)
        return result

    monkeypatch.setattr(batch, "run_job", spy)
    assert main(["study", "-n", "1", "--workers", "1", "--out", str(tmp_path),
                 "--scenario_text", SHORT]) == 0
    assert "study (1 workers):" in seen[0] and "0/3 trials" in seen[0]
    assert "1/3 trials" not in seen[0]
    assert "3/3 trials" in capsys.readouterr().err


def test_help_carries_the_examples(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "ortho-drake simulate --setting shared --meshcat" in out and "``" not in out
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    assert "--graphviz" in capsys.readouterr().out


def test_progress_chunks_change_no_simulated_value():
    from ortho_drake.builders.trial import run_trial
    from ortho_drake.config.scenario import load_scenario

    s = load_scenario(scenario_text="{setting: shared, protocol: {duration: 2.5, "
                                    "distraction_duration: 0.0}}")
    plain, _ = run_trial(s)
    times = []
    chunked, _ = run_trial(s, progress=times.append)
    assert times == [1.0, 2.0, 2.5]
    for key in plain:
        np.testing.assert_array_equal(plain[key], chunked[key], err_msg=key)


def test_patient_reports_the_plan_and_writes_the_surface_and_phantom(tmp_path, capsys):
    assert main(["patient", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "smallest clearance to the outer cortex 2." in out and "closed: True" in out
    import nibabel
    import trimesh

    assert trimesh.load(tmp_path / "bone_surface.stl").is_watertight
    assert nibabel.load(str(tmp_path / "phantom.nii.gz")).shape == (193, 189, 73)
    assert main(["patient", "--scenario_file", "diagrams/scenarios.yaml", "--scenario_name",
                 "synthetic_bone", "--out", str(tmp_path / "none")]) == 0
    assert "no CT (patient.ct is empty)" in capsys.readouterr().out
