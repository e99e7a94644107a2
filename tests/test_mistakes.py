"""A new user's mistakes, typed as they would be: each refused with exit 2 and one line that
names the field (or file, or option), the value and the rule, before anything runs, with no
traceback and nothing written."""

from __future__ import annotations

import pytest

from ortho_drake.cli import main

BINARY = bytes(range(128, 256)) * 4


@pytest.mark.parametrize("text, says", [
    ("{seed: -1}", "seed = -1: must be a non-negative integer"),
    ("{simulator: {integration_scheme: rk5}}",
     "simulator.integration_scheme = 'rk5': must be one of ['bogacki_shampine3'"),
    ("{simulator: {target_realtime_rate: -1}}",
     "simulator.target_realtime_rate = -1.0: must be >= 0"),
    ("{patient: {density_intercept: .nan}}", "patient.density_intercept = nan: must be a finite"),
    ("{patient: {bone_threshold: .nan}}", "patient.bone_threshold = nan: must be a finite"),
    ("{robot: {q_nominal: [.nan, -1.9, -1.6, -1.2, 1.57, 0.0]}}",
     "robot.q_nominal[0] = nan: must be a finite number"),
    ("{demo: {w_times: [0.0, .nan, 40.0]}}", "demo.w_times[1] = nan: must be a finite number"),
    ("{haptic: {k_x: .inf}}", "haptic.k_x = inf: must be a finite number"),
    ("{hapitc: {k_x: 100}}", "hapitc: unknown key (did you mean 'haptic'?"),
    ("{haptic: {k_x: 5}, haptic: {k_y: 7}}", "key 'haptic' is given twice in one mapping"),
    ("{hardware: {ur5: !LcmUr5Driver {lcm_url: 'udp://239.255.76.67:7667?ttl=0'}, "
     "ft: !NetFtDriver {}}}",
     "hardware.ur5.lcm_url = 'udp://239.255.76.67:7667?ttl=0': the scheme must be one of"),
])
@pytest.mark.parametrize("command", ["simulate", "emulate", "reset"])
def test_a_bad_scenario_value_is_one_line_naming_field_value_and_rule(capsys, tmp_path, text,
                                                                       says, command):
    out = tmp_path / "out"
    assert main([command, "--scenario_text", text, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert says in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize("argv, says", [
    (["simulate", "--scenario_file", "{binary}", "--scenario_name", "x"],
     "scenario file '{binary}': not a text (YAML) file"),
    (["sweep", "--spec", "{binary}"], "sweep spec '{binary}': not a text (YAML) file"),
    (["study", "--scheduler", "http://127.0.0.1:8787"],
     "--scheduler 'http://127.0.0.1:8787': not a Dask scheduler address"),
    (["reset", "--scenario_text", "{hardware: {operator: {lcm_url: 'udp://1.2.3.4:5'}}}"],
     "hardware.operator.lcm_url = 'udp://1.2.3.4:5': the scheme must be one of"),
])
def test_a_file_or_address_that_cannot_be_one_is_refused_in_one_line(capsys, tmp_path, argv,
                                                                     says):
    binary = tmp_path / "some.bin"
    binary.write_bytes(BINARY)
    out = tmp_path / "out"
    argv = [a.replace("{binary}", str(binary)) for a in argv]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert says.replace("{binary}", str(binary)) in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (out / "scenario.yaml").exists()


def test_dask_scheduler_address_is_named_as_the_environment_gave_it(capsys, tmp_path,
                                                                    monkeypatch):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "https://127.0.0.1:8787")
    import dask

    dask.config.refresh()
    try:
        assert main(["study", "--out", str(tmp_path / "out")]) == 2
    finally:
        monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
        dask.config.refresh()
    err = capsys.readouterr().err
    assert "DASK_SCHEDULER_ADDRESS 'https://127.0.0.1:8787': not a Dask scheduler" in err
    assert "dashboard" in err


def test_faults_refuses_zero_workers_as_study_and_sweep_do(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["faults", "--workers", "0"])
    assert exit_.value.code == 2
    assert "argument --workers: 0: must be at least 1" in capsys.readouterr().err


def test_reset_never_claims_a_reset_it_could_not_send(capsys):
    """An LCM that cannot be opened (memq is fine; a udpm URL with no multicast route is
    not, which a network namespace without routes shows): exit 2, nothing claimed."""
    import shutil
    import subprocess
    import sys

    if not shutil.which("unshare"):
        pytest.skip("needs unshare for a namespace without a multicast route")
    result = subprocess.run(["unshare", "-n", sys.executable, "-m", "ortho_drake.cli", "reset"],
                            capture_output=True, text=True, timeout=120)
    if "unshare failed" in result.stderr or "Operation not permitted" in result.stderr:
        pytest.skip("cannot make a network namespace here")
    assert result.returncode == 2
    assert "reset sent" not in result.stdout
    assert result.stderr.strip().splitlines() == [
        "ortho-drake: hardware.operator.lcm_url = 'udpm://239.255.76.67:7667?ttl=0': LCM "
        "cannot be opened there (for udpm://, a multicast route: `ip route add 224.0.0.0/4 "
        "dev lo` on a machine alone)"]


def test_a_gaze_recording_on_another_clock_is_refused_with_both_ranges(capsys, tmp_path):
    """Timestamps in Unix seconds (a headset's clock): no sample falls in the run, so w would
    stay 0 the whole trial; refused, saying both time ranges."""
    from ortho_drake.systems.station.gaze_replay import load_gaze_csv, write_gaze_csv

    samples = load_gaze_csv("example_gaze.csv")
    samples[:, 0] += 1.7e9
    path = tmp_path / "epoch.csv"
    write_gaze_csv(path, samples)
    out = tmp_path / "out"
    assert main(["simulate", "--setting", "shared", "--scenario_text",
                 f"{{gaze_replay: {path}}}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "timestamps run from 1.7e+09 to 1.7e+09 s and the run from 0 to 120 s" in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_scenario_file_of_the_users_inside_out_is_never_replaced_or_removed(tmp_path):
    """`study --scenario_file exp/scenario.yaml --out exp [--fresh]`: refused both ways, the
    file byte for byte as it was; a folder the project wrote (manifest, or an earlier
    version's dump of a whole scenario) is still its own to resume or refresh."""
    from ortho_drake.config.scenario import Scenario, dump_scenario
    from ortho_drake.study.results import BASE, ResultsError, ResultsTable

    mine = tmp_path / "exp"
    mine.mkdir()
    text = "mine:\n  setting: shared\n  seed: 4\n"
    (mine / BASE).write_text(text)
    for fresh in (False, True):
        with pytest.raises(ResultsError, match="holds a scenario.yaml this project did not "
                                               "write .* never replaced or removed"):
            ResultsTable(mine, dump_scenario(Scenario()), fresh=fresh)
        assert (mine / BASE).read_text() == text
    old = tmp_path / "old"
    old.mkdir()
    (old / BASE).write_text(dump_scenario(Scenario(seed=3)))
    ResultsTable(old, dump_scenario(Scenario()), fresh=True)  # its own: replaced
    assert not (old / BASE).exists()


def _results_folder(folder, rows: int = 4) -> tuple[str, list[str]]:
    """A results folder of ``rows`` small trials, as the batch writes it: (base, keys)."""
    import numpy as np

    from ortho_drake.analysis.metrics import METRICS
    from ortho_drake.config.scenario import Scenario, dump_scenario
    from ortho_drake.study.results import ResultsTable

    base = dump_scenario(Scenario())
    table = ResultsTable(folder, base)
    (folder / "trials").mkdir(parents=True, exist_ok=True)
    keys = []
    for i in range(rows):
        key = f"{i:064x}"
        row = {"key": key, "version": "test", "setting": "robot", "participant": i,
               "order": 0, "seed": i, **dict.fromkeys(METRICS, 0.25 * i), "sim_time_s": 1.0,
               "wall_s": 2.0, "log": f"trials/p{i}.npz"}
        table.add(row, {"t": np.arange(50.0) * i})
        keys.append(key)
    return base, keys


@pytest.mark.parametrize("what", ["trials.csv", "trials/p2.npz"])
def test_a_results_file_cut_at_any_byte_resumes_with_every_complete_trial(tmp_path, what):
    """A crash (power loss, a full disk) leaves trials.csv or a trial's log cut at any byte:
    the rerun keeps every complete row whose log is whole, says what it dropped, and appends
    to a clean table (50 seeded offsets each)."""
    import shutil

    import numpy as np

    from ortho_drake.study.results import ResultsTable

    whole = tmp_path / "whole"
    base, keys = _results_folder(whole)
    data = (whole / what).read_bytes()
    lines = (whole / "trials.csv").read_bytes().splitlines(keepends=True)
    ends = np.cumsum([len(line) for line in lines])  # byte after each line
    for offset in np.random.default_rng(7).integers(0, len(data), 50):
        cut = tmp_path / f"cut{offset}"
        shutil.copytree(whole, cut)
        (cut / what).write_bytes(data[:offset])
        table = ResultsTable(cut, base)
        if what == "trials.csv":
            complete_rows = int(np.sum(ends[1:] <= offset))  # rows whose newline survived
            expected = set(keys[:complete_rows])
        else:
            expected = set(keys) - {keys[2]}
        assert set(table.rows) == expected, offset
        assert table.dropped or offset in ends, offset
        # What is left reads back again and takes new rows.
        assert set(ResultsTable(cut, base).rows) == expected
        shutil.rmtree(cut)
