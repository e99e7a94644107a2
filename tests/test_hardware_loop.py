"""The emulator and the hardware-mode trial in two processes, over LCM udpm (ttl=0) and RDT on
loopback, inside a private network namespace the test makes (nothing reaches a real interface):
at w = 1 the hole is drilled as in the all-simulated run."""

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from ortho_drake.scenario import load_scenario
from ortho_drake.systems.safety import LIMITING, REASONS
from ortho_drake.trial import run_trial

# Staleness limits of 0.1 s: two processes on a loaded CI machine may pause for tens of ms.
URL = "udpm://239.255.76.67:7667?ttl=0"
HARDWARE = (f"hardware: {{ur5: {{driver: lcm, lcm_url: '{URL}', status_timeout: 0.1}}, "
            "ft: {driver: netft, address: 127.0.0.1, port: 49152, timeout: 0.1}}")


def _wait_for(channel: str, accept: str = "True", seconds: float = 60.0) -> str:
    """A Python one-liner that exits 0 once a message arrives on ``channel`` for which
    ``accept`` (an expression in the message's bytes ``d``) holds, 1 after ``seconds``
    without one: the script waits for the processes themselves, not for fixed times that a
    slow machine overruns."""
    return ("import lcm, sys, time; from ortho_drake.lcmtypes.drake_ur_driver import "
            f"lcmt_ur_command; l = lcm.LCM('{URL}'); got = []; "
            f"end = time.monotonic() + {seconds}; "
            f"l.subscribe('{channel}', lambda c, d: got.append({accept})); "
            "[l.handle_timeout(100) for _ in range(100000) "
            "if not any(got) and time.monotonic() < end]; "
            "sys.exit(0 if any(got) else 1)")


WAIT_FOR_COMMAND = _wait_for("UR_ROBOT_COMMAND")
# The arm moves: a command with a nonzero joint velocity (1 s at most).
WAIT_FOR_MOTION = _wait_for("UR_ROBOT_COMMAND",
                            "any(lcmt_ur_command.decode(d).joint_velocity)", 1.0)


def _namespace_available() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"):
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _namespace_available(),
                    reason="needs root, unshare and ip to make a private network namespace")
def test_emulated_hardware_drills_the_hole_like_the_simulation(tmp_path):
    # A 12 mm hole (through the entry cortex into cancellous bone): the loop's behaviour,
    # in real time, in less than half the default 30 mm hole's minute.
    hole = "protocol: {target_depth: 0.012, distraction_depth: 0.006}"
    text = f"{{setting: robot, {hole}, {HARDWARE}}}"
    python = sys.executable
    script = textwrap.dedent(f"""
        set -e
        ip link set lo up
        ip route add 224.0.0.0/4 dev lo
        {python} -m ortho_drake.cli emulate --scenario_text "{text}" \
            > {tmp_path}/emulator.log 2>&1 &
        EMULATOR=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS')}"
        {python} -m ortho_drake.cli simulate --quiet --scenario_text "{text}" --out {tmp_path}/hw \\
            > {tmp_path}/hardware.log 2>&1 || STATUS=$?
        kill $EMULATOR
        exit ${{STATUS:-0}}
    """)
    result = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True,
                            text=True, timeout=400)
    logs = {name: (tmp_path / name).read_text() if (tmp_path / name).exists() else ""
            for name in ("emulator.log", "hardware.log")}
    assert result.returncode == 0, (result.stderr, logs)
    hardware = json.loads((tmp_path / "hw" / "summary.json").read_text())
    # The same trial, all simulated (the world's truth gives the depth there).
    _, sim = run_trial(load_scenario(scenario_text=f"{{setting: robot, {hole}}}"))
    # The hole is finished on both at nearly the same time: the hardware loop adds the
    # messages' latency (8 ms status, 8 ms commands) and the real-time pacing's jitter. The
    # depth reached is the measured tip's on hardware and the cut front's in simulation.
    assert np.isfinite(hardware["completion_time_s"]) and np.isfinite(sim["completion_time_s"])
    assert hardware["completion_time_s"] == pytest.approx(sim["completion_time_s"], abs=0.5)
    assert hardware["depth_reached_m"] == pytest.approx(sim["depth_reached_m"], abs=5e-4)
    assert hardware["impulse_Ns"] == pytest.approx(sim["impulse_Ns"], rel=0.05)
    # It kept real time (the Simulator paced at rate 1), and says so.
    assert hardware["realtime_rate"] == pytest.approx(1.0, abs=0.05)
    assert hardware["max_lag_s"] < 1.0
    # The hardware run saw no ground truth: its tip metrics are unknown, not made up.
    assert np.isnan(hardware["peak_thrust_N"]) and np.isnan(hardware["max_lateral_m"])




@pytest.mark.skipif(not _namespace_available(),
                    reason="needs root, unshare and ip to make a private network namespace")
def test_killing_the_emulator_stops_the_arm_until_the_operator_resets(tmp_path):
    """The devices go silent mid-run (the emulator killed): zero joint velocity within two
    status periods past the staleness limit, the stale streams reported; the emulator back:
    the safe state holds until the operator's reset (`ortho-drake reset`), then the arm
    moves again."""
    protocol = "protocol: {duration: 20.0, distraction_duration: 2.0}"
    text = f"{{setting: robot, {protocol}, {HARDWARE}}}"
    python = sys.executable
    emulate = f'{python} -m ortho_drake.cli emulate --scenario_text "{text}"'
    script = textwrap.dedent(f"""
        ip link set lo up
        ip route add 224.0.0.0/4 dev lo
        {emulate} > {tmp_path}/emulator1.log 2>&1 &
        EMULATOR=$!
        {python} -m ortho_drake.cli simulate --quiet --scenario_text "{text}" \
            --out {tmp_path}/hw > {tmp_path}/hardware.log 2>&1 &
        HARDWARE=$!
        {python} -c "{WAIT_FOR_COMMAND}"
        sleep 3
        kill $EMULATOR
        sleep 1
        {emulate} > {tmp_path}/emulator2.log 2>&1 &
        EMULATOR=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS')}"
        sleep 1
        # The operator presses reset and again, once a second, until the arm moves: a press
        # counts only once the trial has seen the fresh streams (it may lag the wall clock on
        # a loaded machine), and one UDP datagram can be lost.
        for press in 1 2 3 4 5 6 7 8; do
            {python} -m ortho_drake.cli reset --scenario_text "{text}" >> {tmp_path}/reset.log 2>&1
            {python} -c "{WAIT_FOR_MOTION}" && break
        done
        wait $HARDWARE
        STATUS=$?
        kill $EMULATOR
        exit $STATUS
    """)
    result = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True,
                            text=True, timeout=240)
    logs = {p.name: p.read_text() for p in tmp_path.glob("*.log")}
    assert result.returncode == 0, (result.stderr, logs)
    with np.load(tmp_path / "hw" / "trial.npz") as npz:
        t, age = npz["t"], npz["ur5_status"][:, 0]
        safe = (npz["safety_mode"][:, 0] == 3.0).astype(float)
        reasons, v_cmd = npz["safety_reasons"], npz["v_cmd"]
        x_T = npz["x_T"]
    moving = np.max(np.abs(v_cmd), axis=1) > 0.0
    assert moving[: np.argmax(safe > 0.5)].any()  # it drove before the streams went silent
    limit, status_period = 0.1, 0.008
    stale = np.flatnonzero(age > limit)
    assert stale.size, "the status never went stale: was the emulator killed?"
    t_limit = t[stale[0]]
    cleared = np.flatnonzero((t > t_limit) & (safe == 0.0))
    assert cleared.size, "the reset did not clear the safe state"
    after = (t >= t_limit + 2 * status_period) & (t < t[cleared[0]])
    assert not moving[after].any()
    assert np.all(safe[after] == 1.0)
    # The handle is held where it was: the simulated hand, now at w = 0, pushes on, and the
    # hold spring (5000 N/m) lets it yield no more than the device's 12 N allow, 2.4 mm.
    assert np.max(np.linalg.norm(x_T[after] - x_T[after][0], axis=1)) < 12.0 / 5000.0
    fired = {name for name, on in zip(REASONS, reasons[stale[0] + 2], strict=True)
             if on and name not in LIMITING}
    assert fired == {"ur5_stale", "ft_stale"}  # the arm's and the sensor's
    # The emulator came back (fresh statuses again) and the arm stayed stopped, latched, until
    # the reset; then it moved again.
    back = (t > t_limit) & (age < limit)
    waited = back & (t < t[cleared[0]])
    assert waited.sum() >= 100 and np.all(safe[waited] == 1.0) and not moving[waited].any()
    # Nothing latched at the end (a limit, such as the tool speed's while the arm catches up
    # with the handle, may still act).
    assert moving[cleared[0]:].any() and not reasons[-1][len(LIMITING):].any()


@pytest.mark.skipif(not _namespace_available(),
                    reason="needs root, unshare and ip to make a private network namespace")
def test_emulate_runs_for_its_duration_in_real_time():
    text = f"{{setting: robot, {HARDWARE}}}"
    script = (f"ip link set lo up && ip route add 224.0.0.0/4 dev lo && "
              f'{sys.executable} -m ortho_drake.cli emulate --duration 2.0 '
              f'--scenario_text "{text}"')
    process = subprocess.Popen(["unshare", "-n", "sh", "-c", script], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    first = process.stdout.readline()  # printed when the world is built, before it runs
    t0 = time.perf_counter()
    _, stderr = process.communicate(timeout=120)
    running = time.perf_counter() - t0
    assert process.returncode == 0, stderr
    assert first.startswith("emulating: UR5 on udpm://")
    # Paced: 2 s simulated take 2 s (unpaced this world runs several times faster).
    assert 2.0 <= running < 4.0
