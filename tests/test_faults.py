"""Fault injection (ortho_drake/builders/faults.py): each kind does to its ports what it says, only
in its window; and the fault campaign (ortho_drake/study/fault_campaign.py) on a short hole."""

from __future__ import annotations

import csv
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from ortho_drake.builders.faults import COMMAND_TIMEOUT, PORT_SIZES, PortFault, world_scenario
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.config.scenario import FaultConfig, ScenarioError, load_scenario
from ortho_drake.study.fault_campaign import CAMPAIGN, evaluate
from ortho_drake.systems.controller.safety import FRESH, REASONS

SAMPLE = np.r_[1.0, 1.0, 0.0, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
HEALTHY = {"gaze.sample": SAMPLE, "ft.wrench_S": np.array([0.1, 0.2, -3.0, 0.0, 0.0, 0.0]),
           "ur5.v_cmd": np.full(6, 0.01), "participant.f_hand_Th": np.array([0.0, 0.0, 4.0]),
           **{k: np.array(v) for k, v in FRESH.items()}}


class Rig:
    """One PortFault in a Simulator with its inputs fixed to healthy values."""

    def __init__(self, kind, start=1.0, duration=0.5, size=0.0, period=1.0):
        self.fault = PortFault(FaultConfig(kind, start, duration, size, period), seed=3)
        self.sim = Simulator(self.fault)
        self.ctx = self.sim.get_mutable_context()
        for name in self.fault.ports:
            self.set(name, HEALTHY[name])

    def set(self, name, value):
        self.fault.GetInputPort(name).FixValue(self.ctx, np.asarray(value, float))

    def at(self, t, name=None):
        self.sim.AdvanceTo(t)
        return self.fault.GetOutputPort(name or self.fault.ports[0]).Eval(self.ctx).copy()


def test_outside_its_window_every_fault_passes_its_ports_unchanged():
    for kind, size in (("gaze_dropout", 0), ("gaze_loss", 0), ("gaze_noise", 3),
                       ("gaze_bias", 5), ("ft_spike", 50), ("ft_drift", 1), ("ft_dropout", 0),
                       ("ft_nan", 0),
                       ("command_delay", 0.05), ("command_drop", 0), ("hand_spike", 8),
                       ("hand_release", 0)):
        rig = Rig(kind, size=size)
        for t in (0.5, 2.0):
            for name in rig.fault.ports:
                np.testing.assert_array_equal(rig.at(t, name), HEALTHY[name], err_msg=kind)


def test_gaze_faults():
    rig = Rig("gaze_dropout")
    assert rig.at(1.2)[1] == 0.0  # invalid
    rig = Rig("gaze_loss")
    rig.at(1.1)
    rig.set("gaze.sample", np.r_[2.0, SAMPLE[1:]])  # a new sample during the loss
    assert rig.at(1.2)[0] == 1.0  # the old one stays
    assert rig.at(1.3, "gaze.status")[0] == pytest.approx(0.3)
    for kind, size in (("gaze_bias", 5.0), ("gaze_noise", 3.0)):
        rig = Rig(kind, size=size, duration=1.0)
        angles = []
        for k in range(200):
            d = rig.at(1.0 + 0.004 * k)[12:15]
            assert np.linalg.norm(d) == pytest.approx(1.0)
            angles.append(math.degrees(math.acos(np.clip(d @ SAMPLE[12:15], -1, 1))))
        if kind == "gaze_bias":
            np.testing.assert_allclose(angles, 5.0, atol=1e-9)
        else:
            assert np.sqrt(np.mean(np.square(angles))) == pytest.approx(3.0, rel=0.15)


def test_force_sensor_faults():
    rig = Rig("ft_spike", size=50.0, period=0.2, duration=1.0)
    spikes = [rig.at(0.99 + 0.001 * k)[2] for k in range(1, 1001)]
    assert sum(1 for f in spikes if f > 40.0) == 5  # one 1 ms sample every 0.2 s
    rig = Rig("ft_drift", size=2.0)
    assert rig.at(1.25)[2] == pytest.approx(-3.0 + 0.5)
    rig = Rig("ft_dropout")
    rig.at(1.1)
    rig.set("ft.wrench_S", np.zeros(6))
    np.testing.assert_array_equal(rig.at(1.2), HEALTHY["ft.wrench_S"])  # frozen
    assert rig.at(1.4, "ft.status")[0] == pytest.approx(0.4)


def test_command_faults_and_what_the_arm_reports():
    rig = Rig("command_drop", duration=1.0)
    rig.at(1.01)
    rig.set("ur5.v_cmd", np.full(6, 0.02))
    np.testing.assert_array_equal(rig.at(1.05), np.full(6, 0.01))  # coasting on the last
    np.testing.assert_array_equal(rig.at(1.0 + COMMAND_TIMEOUT + 0.01), np.zeros(6))
    # executed and sent differ since the new command at 1.01 s
    assert rig.at(1.3, "ur5.status")[4] == pytest.approx(0.29, abs=0.002)
    rig = Rig("command_delay", size=0.05, duration=1.0)
    rig.at(1.1)
    rig.set("ur5.v_cmd", np.full(6, 0.03))
    np.testing.assert_array_equal(rig.at(1.14), np.full(6, 0.01))  # not yet
    np.testing.assert_array_equal(rig.at(1.152), np.full(6, 0.03))  # 50 ms later
    rig = Rig("command_delay", size=0.05, duration=1.0)
    rig.at(1.1)
    rig.set("ur5.v_cmd", np.full(6, 0.03))
    assert rig.at(1.13, "ur5.status")[4] == pytest.approx(0.03, abs=0.002)


def test_hand_faults():
    rig = Rig("hand_spike", size=8.0, period=1.0, duration=2.0)
    assert rig.at(1.02)[2] == 12.0 and rig.at(1.06)[2] == 4.0 and rig.at(2.01)[2] == 12.0
    rig = Rig("hand_release")
    np.testing.assert_array_equal(rig.at(1.2), np.zeros(3))


def test_far_cortex_makes_the_bone_end_before_the_plan():
    s = load_scenario("diagrams/scenarios.yaml", "synthetic_bone",
                      "faults: [{kind: far_cortex, size: 0.02}]")
    world = world_scenario(s)
    thickness = [layer.thickness for layer in world.patient.layers]
    assert sum(thickness) == pytest.approx(0.02)
    assert [layer.name for layer in world.patient.layers] == ["cortical", "cancellous",
                                                              "far_cortical"]
    assert s.patient.layers[-1].thickness == 0.0015 and sum(
        layer.thickness for layer in s.patient.layers) > 0.03  # the plan's bone unchanged


@pytest.mark.parametrize("text, message", [
    ("faults: [{kind: ft_glitch}]", "faults[0].kind = 'ft_glitch': must be one of"),
    ("faults: [{kind: ft_spike, size: 1000}]", "faults[0].size = 1000.0: must be <= 500"),
    ("faults: [{kind: ft_spike, start: 200}]", "faults[0].start = 200.0 s: at or after the end"),
    ("faults: [{kind: far_cortex, size: 0.04}]", "before the planned depth"),
    ("faults: [{kind: hand_release, duration: 0}]", "faults[0].duration = 0.0: must be > 0"),
    ("faults: [{kind: command_delay, size: 0.0}]", "faults[0].size = 0.0: must be >= 0.001"),
    ("faults: [{kind: ft_spike}]\nhardware: {gaze: !LcmGazeDriver {}}", "with real devices"),
])
def test_bad_fault_specs_are_named(text, message):
    with pytest.raises(ScenarioError, match=re.escape(message)):
        preflight(load_scenario(scenario_text=text))  # the far cortex's depth needs the bone


def test_port_sizes_match_the_station():
    from ortho_drake.builders.station import make_station

    station = make_station(load_scenario()).diagram
    for name, size in PORT_SIZES.items():
        if station.HasOutputPort(name):
            assert station.GetOutputPort(name).size() == size
        elif station.HasInputPort(name):
            assert station.GetInputPort(name).size() == size


def test_the_campaign_on_a_short_hole(tmp_path):
    """Two faults x two settings on a 4 mm hole, the faults from 3 s: each row passes, the
    sensor dropout fires its rule in time, and the CSV has every row."""
    cmd = [sys.executable, "-m", "ortho_drake.cli", "faults", "--only",
           "ft_dropout_0.5s,far_cortex_20mm", "--settings", "robot,human", "--start", "3",
           "--workers", "2", "--quiet", "--out", str(tmp_path),
           "--scenario_text", "{protocol: {target_depth: 0.004, distraction_duration: 0.0}}"]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    # A far cortex at 20 mm is past a 4 mm plan: the campaign says so before running anything.
    assert result.returncode == 2 and "before the planned depth" in result.stderr
    cmd[cmd.index("ft_dropout_0.5s,far_cortex_20mm")] = "ft_dropout_0.5s,hand_release_5s"
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    with open(tmp_path / "faults.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["fault"], r["setting"]) for r in rows] == [
        ("ft_dropout_0.5s", "robot"), ("ft_dropout_0.5s", "human"),
        ("hand_release_5s", "robot"), ("hand_release_5s", "human")]
    assert all(r["pass"] == "True" for r in rows)
    for r in rows[:2]:
        assert "ft_stale" in r["rules"] and float(r["to_stop_s"]) <= 0.05 + 0.05
        assert r["finished"] == "True"  # the operator's reset let it finish
    assert "4 of 4 pass" in result.stdout


def test_the_campaign_fails_a_row_that_breaks_a_limit():
    """The evaluation itself: a drill 1.2 mm past the plan fails, naming why."""
    s = load_scenario(scenario_text="{faults: [{kind: ft_spike, start: 1.0}]}")
    t = np.arange(0.0, 3.0, 0.01)
    logs = {"t": t, "depth": np.full((t.size, 1), s.protocol.target_depth + 0.0012),
            "lateral_offset": np.zeros((t.size, 1)), "safety_mode": np.zeros((t.size, 1)),
            "safety_reasons": np.zeros((t.size, len(REASONS))), "completion_time": np.array([2.0])}
    row = evaluate("ft_spikes_100N", s, logs)
    assert not row["pass"] and "past the limit" in row["why"]
    assert set(CAMPAIGN) >= {"far_cortex_20mm", "blinks", "hand_release_5s"}


def test_ctrl_c_during_the_campaign_says_what_ran_and_that_nothing_is_kept(tmp_path,
                                                                           monkeypatch):
    import ortho_drake.study.fault_campaign as campaign
    from ortho_drake.study.batch import Interrupted

    def one_then_ctrl_c(function, jobs, workers):
        yield {"fault": jobs[0][1], "setting": jobs[0][2]}
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign, "run_tasks", one_then_ctrl_c)
    only = ("ft_spikes_100N", "ft_dropout_0.5s")
    with pytest.raises(Interrupted, match=r"interrupted after 1 of 6 campaign trials; "
                                          r"faults.csv is written when the campaign ends"):
        campaign.run_campaign(load_scenario(), tmp_path / "out", only, workers=1)
    assert not (tmp_path / "out" / "faults.csv").exists()
