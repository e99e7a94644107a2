"""The loop of a run with real devices under SCHED_FIFO (hardware.realtime_priority): granted for
the run's thread alone and given back after, refused with the limit and its fix, and the
fixation pipeline's process kept under the ordinary scheduler."""

import os
import resource
import subprocess
import sys

import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.builders.simulation import simulate
from ortho_drake.config.scenario import ScenarioError, load_scenario
from ortho_drake.framework.realtime_scheduling import RealtimePriorityError, realtime_priority
from ortho_drake.gaze.pipeline_process import NICENESS, PipelineProcess

REAL = "hardware: {ur5: !LcmUr5Driver {}, ft: !NetFtDriver {}, realtime_priority: %d}"


def _may_raise_priority() -> bool:
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 20


# CI runs as root: there a refusal is a failure, not a skip.
needs_rtprio = pytest.mark.skipif(
    not _may_raise_priority() and not os.environ.get("CI"),
    reason="needs root or an RLIMIT_RTPRIO of 20 to take SCHED_FIFO")


def _policy() -> tuple[int, int]:
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


@needs_rtprio
def test_a_run_with_real_devices_runs_its_loop_under_sched_fifo_and_gives_it_back():
    builder = DiagramBuilder()
    builder.AddSystem(ConstantVectorSource([1.0]))
    diagram = builder.Build()
    seen = []

    def check(context) -> bool:
        seen.append(_policy())
        return False

    before = _policy()
    scenario = load_scenario(scenario_text="{%s}" % (REAL % 20))
    simulate(diagram, scenario, 0.05, check=check)
    assert seen and set(seen) == {(os.SCHED_FIFO, 20)}
    assert _policy() == before
    # Priority 0 (the default) and a simulated run leave the scheduler alone.
    seen.clear()
    simulate(diagram, load_scenario(scenario_text="{%s}" % (REAL % 0)), 0.05, check=check)
    simulate(diagram, load_scenario(), 0.05, check=check)
    assert set(seen) == {before}


def test_a_priority_the_system_refuses_stops_the_run_before_anything_is_sent(tmp_path):
    """Without CAP_SYS_NICE and with an rtprio limit of 0, the preflight names the field, the
    limit and how to grant it."""
    script = (
        "import resource\n"
        "from ortho_drake.builders.preflight_checks import preflight\n"
        "from ortho_drake.config.scenario import ScenarioError, load_scenario\n"
        f"s = load_scenario(scenario_text={'{' + REAL % 50 + '}'!r})\n"
        "resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))\n"
        "try:\n"
        "    preflight(s)\n"
        "except ScenarioError as e:\n"
        "    print(e)\n"
        "    raise SystemExit(3)\n")
    # Root keeps its uid (a checkout in a 0700 folder stays readable for lazy imports) and
    # loses only CAP_SYS_NICE (util-linux's setpriv: out of the bounding and inheritable sets).
    drop = (["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
            if os.geteuid() == 0 else [])
    result = subprocess.run([*drop, sys.executable, "-c", script], capture_output=True,
                            text=True, cwd=tmp_path, timeout=120)
    assert result.returncode == 3, result.stderr
    message = result.stdout
    assert "hardware.realtime_priority = 50" in message
    assert "RLIMIT_RTPRIO is 0" in message and "rtprio" in message and ": 0" in message
    # A simulated run asks for nothing, so nothing is refused.
    script_simulated = script.replace(REAL % 50, "hardware: {realtime_priority: 50}")
    assert subprocess.run([*drop, sys.executable, "-c", script_simulated], cwd=tmp_path,
                          timeout=120).returncode == 0


@pytest.mark.parametrize("value", [-1, 100])
def test_a_priority_out_of_range_is_refused_with_its_limits(value):
    with pytest.raises(ScenarioError, match=rf"hardware.realtime_priority = {value}: must be"):
        load_scenario(scenario_text="{%s}" % (REAL % value))
    with pytest.raises(RealtimePriorityError, match="1..99"):
        with realtime_priority(value):
            pass


@needs_rtprio
def test_the_fixation_pipeline_started_by_a_real_time_loop_runs_under_the_ordinary_scheduler():
    with realtime_priority(30):
        process = PipelineProcess(load_scenario().segmenter, seed=0)
    try:
        pid = process.process.pid
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        assert os.getpriority(os.PRIO_PROCESS, pid) == min(os.getpriority(
            os.PRIO_PROCESS, 0) + NICENESS, 19)
    finally:
        process.close()
