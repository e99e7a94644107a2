"""Trials as Dask tasks, results written as they finish: a killed worker, an interrupted and
resumed run, a folder of another scenario, an unreachable scheduler."""

import csv
import os
import signal
import threading
import time
from pathlib import Path

import dask
import pytest
from conftest import SHORT
from distributed import Client, LocalCluster

import ortho_drake.study.results as results
from ortho_drake.config.scenario import dump_scenario, load_scenario
from ortho_drake.study.results import ResultsError, ResultsTable
from ortho_drake.study.study import run_trials
from ortho_drake.study.workers import SchedulerError, run_tasks, scheduler_address


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _same_trials(a: list[dict], b: list[dict]) -> None:
    """Equal rows, every column but the wall time."""
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in a]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in b]


def test_a_killed_worker_leaves_every_trial_done_exactly_once(short_serial, tmp_path):
    s = load_scenario(scenario_text=SHORT)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        pids = client.run(os.getpid)
        killed = []

        def kill_one_when_the_first_trial_is_in():
            # Then two trials remain for two workers: the one killed is in the middle of one.
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                if (tmp_path / "trials.csv").exists() and len(_rows(tmp_path / "trials.csv")):
                    pid = sorted(pids.values())[0]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
                time.sleep(0.05)

        killer = threading.Thread(target=kill_one_when_the_first_trial_is_in)
        killer.start()
        batch = run_trials(s, 1, tmp_path, scheduler=cluster.scheduler_address)
        killer.join()
        assert killed, "the first trial never arrived"
        assert killed[0] not in client.run(os.getpid).values()  # the nanny started another
    assert batch.ran == 3 and len(batch.rows) == 3
    table = _rows(tmp_path / "trials.csv")
    assert len(table) == 3 and len({r["key"] for r in table}) == 3  # each exactly once
    _same_trials(table, _rows(short_serial / "trials.csv"))


def test_an_interrupted_run_resumes_with_only_the_missing_trials(short_serial, tmp_path,
                                                                 monkeypatch):
    s = load_scenario(scenario_text=SHORT)
    add = ResultsTable.add
    written = []

    def interrupted_after_the_first(self, row, logs):
        add(self, row, logs)
        written.append(row["key"])
        raise KeyboardInterrupt  # what Ctrl-C does between two trials

    monkeypatch.setattr(ResultsTable, "add", interrupted_after_the_first)
    two = ("robot", "shared")  # two of the three trials: the shortest batch with a missing one
    with pytest.raises(KeyboardInterrupt):
        run_trials(s, 1, tmp_path, workers=1, settings=two)
    monkeypatch.setattr(ResultsTable, "add", add)
    first = _rows(tmp_path / "trials.csv")
    assert [r["key"] for r in first] == written  # one trial, its row and its logs
    assert (tmp_path / first[0]["log"]).exists()
    assert not list(tmp_path.rglob("*.partial"))

    ran = []
    run_tasks_ = run_tasks

    def counting(function, jobs, *args, **kwargs):
        jobs = list(jobs)
        ran.extend(job.key for job in jobs)
        yield from run_tasks_(function, jobs, *args, **kwargs)

    monkeypatch.setattr("ortho_drake.study.batch.run_tasks", counting)
    batch = run_trials(s, 1, tmp_path, workers=1, settings=two)
    assert (batch.ran, batch.skipped) == (1, 1)
    assert len(ran) == 1 and written[0] not in ran  # only the missing trial ran
    table = _rows(tmp_path / "trials.csv")
    assert len(table) == 2
    assert next(r for r in table if r["key"] == written[0]) == first[0]  # kept, not rerun
    _same_trials(table, [r for r in _rows(short_serial / "trials.csv") if r["setting"] in two])
    # Once complete, a rerun runs nothing; fresh forgets what the folder held.
    ran.clear()
    assert run_trials(s, 1, tmp_path, workers=1, settings=two).ran == 0 and ran == []
    assert ResultsTable(tmp_path, dump_scenario(s), fresh=True).rows == {}


def _one_trial(table: ResultsTable) -> None:
    """A row and its log in the table, as a finished trial leaves them."""
    import numpy as np

    from ortho_drake.analysis.metrics import METRICS

    (table.out_dir / "trials").mkdir(exist_ok=True)
    table.add({"key": "abc", "version": "test", "setting": "robot", "participant": 0,
               "order": 0, "seed": 1, **dict.fromkeys(METRICS, 0.0), "sim_time_s": 1.0,
               "wall_s": 1.0, "log": "trials/p0.npz"}, {"t": np.zeros(2)})


def test_a_folder_of_another_scenario_is_refused_and_keys_follow_the_scenario(tmp_path):
    s = load_scenario(scenario_text=SHORT)
    table = ResultsTable(tmp_path, dump_scenario(s))
    assert not (tmp_path / "scenario.yaml").exists()  # written with the first trial
    _one_trial(table)
    other = load_scenario(scenario_text="{attention: {alpha0: 0.2}}")
    with pytest.raises(ResultsError, match="holds trials of another base scenario"):
        ResultsTable(tmp_path, dump_scenario(other))
    ResultsTable(tmp_path, dump_scenario(other), fresh=True)  # replaces them
    a, b = dump_scenario(s), dump_scenario(other)
    assert results.trial_key(a) == results.trial_key(a) != results.trial_key(b)


def test_an_unreadable_row_is_dropped_and_said_and_its_trial_runs_again(tmp_path):
    s = dump_scenario(load_scenario())
    _one_trial(ResultsTable(tmp_path, s))
    (tmp_path / "trials.csv").write_text("key,seed,log\nabc,not-a-number,trials/p0.npz\n")
    table = ResultsTable(tmp_path, s)
    assert table.rows == {} and len(table.dropped) == 1
    assert "trials.csv line 2: cannot be read (invalid literal for int()" in table.dropped[0]


def test_a_table_without_keys_is_refused_by_name(tmp_path):
    # An earlier version's study folder: its trials.csv has no key column and no scenario.yaml.
    (tmp_path / "trials.csv").write_text("participant,setting,seed\n0,robot,1\n")
    with pytest.raises(ResultsError, match=r"trials.csv: not a table of trials by key \(no "
                                           r"'key' column"):
        ResultsTable(tmp_path, dump_scenario(load_scenario()))
    assert ResultsTable(tmp_path, dump_scenario(load_scenario()), fresh=True).rows == {}


def test_the_scheduler_comes_from_the_option_or_dask_config(monkeypatch):
    assert scheduler_address("tcp://127.0.0.1:9") == "tcp://127.0.0.1:9"
    with dask.config.set({"scheduler-address": "tcp://127.0.0.1:8786"}):  # DASK_SCHEDULER_ADDRESS
        assert scheduler_address(None) == "tcp://127.0.0.1:8786"
    with dask.config.set({"scheduler-address": None}):
        assert scheduler_address(None) is None
    # A resumed batch with nothing left to run reaches no scheduler.
    assert list(run_tasks(abs, [], scheduler="tcp://127.0.0.1:9", timeout=1.0)) == []
    # Nothing listens there (loopback only): a clear error, not a hang.
    with pytest.raises(SchedulerError, match="'tcp://127.0.0.1:9': cannot connect"):
        list(run_tasks(abs, [1, 2], scheduler="tcp://127.0.0.1:9", timeout=1.0))


def _pid(_job) -> int:
    return os.getpid()


def test_tasks_run_in_this_process_with_one_worker_and_in_a_cluster_with_two():
    assert list(run_tasks(_pid, [1, 2], workers=1)) == [os.getpid()] * 2
    pids = list(run_tasks(_pid, range(6), workers=2))
    assert len(pids) == 6 and os.getpid() not in pids and len(set(pids)) <= 2


def _group_alive(pgid: int) -> list[int]:
    """The processes of process group ``pgid`` still alive (zombies are gone)."""
    alive = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive.append(int(entry.name))
    return alive


def test_ctrl_c_during_a_study_is_one_line_exit_130_and_no_worker_left(tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the study's whole process group (the CLI,
    the Dask nanny and worker processes), once the first trial is in."""
    import subprocess
    import sys

    out = tmp_path / "res"
    study = subprocess.Popen(
        [sys.executable, "-m", "ortho_drake.cli", "study", "-n", "1", "--workers", "2",
         "--quiet", "--scenario_text", SHORT, "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    while not ((out / "trials.csv").exists() and _rows(out / "trials.csv")):
        assert study.poll() is None, study.communicate()
        assert time.monotonic() < deadline, "the first trial never arrived"
        time.sleep(0.05)
    os.killpg(study.pid, signal.SIGINT)
    _, err = study.communicate(timeout=60)
    gone = time.monotonic()
    while _group_alive(study.pid) and time.monotonic() < gone + 5.0:
        time.sleep(0.05)
    assert _group_alive(study.pid) == [], "workers left running 5 s after the study ended"
    assert study.returncode == 130
    kept = len(_rows(out / "trials.csv"))
    assert err.splitlines() == [f"ortho-drake: interrupted; {kept} of 3 trials kept in {out}; "
                                "rerun the same command to resume"], err
