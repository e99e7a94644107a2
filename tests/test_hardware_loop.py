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

from ortho_drake.builders.trial import run_trial
from ortho_drake.config.scenario import load_scenario
from ortho_drake.systems.controller.safety import LIMITING, REASONS

# Staleness limits of 0.1 s: two processes on a loaded CI machine may pause for tens of ms.
URL = "udpm://239.255.76.67:7667?ttl=0"
HARDWARE = (f"hardware: {{ur5: !LcmUr5Driver {{lcm_url: '{URL}', status_timeout: 0.1}}, "
            "ft: !NetFtDriver {address: 127.0.0.1, port: 49152, timeout: 0.1}}")


def _wait_for(channel: str, accept: str = "True", seconds: float = 60.0, count: int = 1) -> str:
    """A Python one-liner that exits 0 once ``count`` messages in a row arrive on ``channel``
    for which ``accept`` (an expression in the message's bytes ``d``) holds, 1 after
    ``seconds`` without: the script waits for the processes' states, not for fixed times that
    a slow machine overruns."""
    return ("import lcm, sys, time; from ortho_drake.hardware.lcmtypes.drake_ur_driver import "
            f"lcmt_ur_command; l = lcm.LCM('{URL}'); run = [0]; "
            f"end = time.monotonic() + {seconds}; "
            f"l.subscribe('{channel}', lambda c, d: run.__setitem__(0, run[0] + 1 "
            f"if ({accept}) else 0)); "
            f"[l.handle_timeout(100) for _ in range(1000000) "
            f"if run[0] < {count} and time.monotonic() < end]; "
            f"sys.exit(0 if run[0] >= {count} else 1)")


MOVING = "any(lcmt_ur_command.decode(d).joint_velocity)"
# The arm drives: commands with a nonzero joint velocity; held: 25 zero commands in a row
# (0.2 s: the latched safe state, not a zero crossing of the servo).
WAIT_FOR_MOTION = _wait_for("UR_ROBOT_COMMAND", MOVING, 2.0)
WAIT_FOR_HOLD = _wait_for("UR_ROBOT_COMMAND", f"not {MOVING}", 30.0, count=25)


def _namespace_available() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare") or not shutil.which("ip"):
        return False
    return subprocess.run(["unshare", "-n", "true"], capture_output=True).returncode == 0


# CI has root, unshare and ip (.ci/run installs iproute2): there a missing one is a failure,
# not a skip.
needs_namespace = pytest.mark.skipif(
    not _namespace_available() and not os.environ.get("CI"),
    reason="needs root, unshare and ip to make a private network namespace")


@needs_namespace
def test_emulated_hardware_drills_the_hole_like_the_simulation(tmp_path):
    """The whole 30 mm hole at w = 1, the trial's process against the emulated driver's rules
    (commands stamped on the wall clock, taken within expire_sec) in another."""
    text = f"{{setting: robot, {HARDWARE}}}"
    python = sys.executable
    script = textwrap.dedent(f"""
        set -e
        trap 'kill $EMULATOR 2> /dev/null' EXIT  # whatever ends the script
        ip link set lo up
        ip route add 224.0.0.0/4 dev lo
        {python} -m ortho_drake.cli emulate --scenario_text "{text}" \
            > {tmp_path}/emulator.log 2>&1 &
        EMULATOR=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS')}"
        {python} -m ortho_drake.cli simulate --quiet --scenario_text "{text}" --out {tmp_path}/hw \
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
    _, sim = run_trial(load_scenario(scenario_text="{setting: robot}"))
    # The hole is finished on both at nearly the same time: the hardware loop adds the
    # messages' latency (8 ms status, 8 ms commands) and the real-time pacing's jitter. The
    # depth reached is the measured tip's on hardware and the cut front's in simulation.
    assert np.isfinite(hardware["completion_time_s"]) and np.isfinite(sim["completion_time_s"])
    assert hardware["completion_time_s"] == pytest.approx(sim["completion_time_s"], abs=0.5)
    assert hardware["depth_reached_m"] == pytest.approx(sim["depth_reached_m"], abs=5e-4)
    assert hardware["impulse_Ns"] == pytest.approx(sim["impulse_Ns"], rel=0.05)
    # It kept real time (the Simulator paced at rate 1), and says how well.
    assert hardware["realtime_rate"] == pytest.approx(1.0, abs=0.05)
    assert hardware["max_lag_s"] < 1.0
    assert 0.0 < hardware["cpu_load"] < 2.0  # the share of a core the loop took
    # The hardware run saw no ground truth: its tip metrics are unknown, not made up.
    assert np.isnan(hardware["peak_thrust_N"]) and np.isnan(hardware["max_lateral_m"])


@needs_namespace
def test_killing_the_emulator_stops_the_arm_until_the_operator_resets(tmp_path):
    """The devices go silent mid-run (the emulator killed): zero joint velocity within two
    status periods past the staleness limit, the stale streams reported; the emulator back:
    the safe state holds until the operator's reset (`ortho-drake reset`), then the arm
    moves again. Every step waits for the state it needs, not for a time."""
    protocol = "protocol: {duration: 20.0, distraction_duration: 2.0}"
    text = f"{{setting: robot, {protocol}, {HARDWARE}}}"
    python = sys.executable
    emulate = f'{python} -m ortho_drake.cli emulate --scenario_text "{text}"'
    script = textwrap.dedent(f"""
        # Whatever ends the script (a wait that timed out included), nothing is left running.
        trap 'kill $EMULATOR $HARDWARE 2> /dev/null' EXIT
        ip link set lo up
        ip route add 224.0.0.0/4 dev lo
        {emulate} > {tmp_path}/emulator1.log 2>&1 &
        EMULATOR=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS')}" || exit 11
        {python} -m ortho_drake.cli simulate --quiet --scenario_text "{text}" \
            --out {tmp_path}/hw > {tmp_path}/hardware.log 2>&1 &
        HARDWARE=$!
        {python} -c "{_wait_for('UR_ROBOT_COMMAND', MOVING, 60.0, count=25)}" || exit 12
        kill $EMULATOR
        {python} -c "{WAIT_FOR_HOLD}" || exit 13
        {emulate} > {tmp_path}/emulator2.log 2>&1 &
        EMULATOR=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS', count=25)}" || exit 14
        # The operator presses reset until the arm moves: a press counts only once the trial
        # has seen the fresh streams, and one UDP datagram can be lost.
        for press in 1 2 3 4 5 6 7 8 9 10; do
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
    assert result.returncode == 0, (result.returncode, result.stderr, logs)
    with np.load(tmp_path / "hw" / "trial.npz") as npz:
        t, age = npz["t"], npz["ur5_status"][:, 0]
        safe = (npz["safety_mode"][:, 0] == 3.0).astype(float)
        reasons, v_cmd = npz["safety_reasons"], npz["v_cmd"]
        x_Th = npz["x_Th"]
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
    assert np.max(np.linalg.norm(x_Th[after] - x_Th[after][0], axis=1)) < 12.0 / 5000.0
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


@needs_namespace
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


@needs_namespace
def test_a_shared_hardware_trial_takes_its_gaze_from_the_headset_stand_in(tmp_path):
    """The whole kit emulated, in its own processes: the arm and the F/T box (``emulate``),
    the HoloLens 2 serving the simulated participant's eyes over hl2ss and drawing the AR
    overlay (``emulate-headset``), and the shared-setting trial against them: the gaze arrives
    fresh and valid, attention moves w, the arm drills, and the run ends cleanly."""
    gaze = ("gaze: !Hl2ssGazeDriver {host: 127.0.0.1, ar_overlay: true}")
    text = (f"{{setting: shared, protocol: {{duration: 6.0, distraction_duration: 2.0}}, "
            f"{HARDWARE[:-1]}, {gaze}}}}}")
    python = sys.executable
    script = textwrap.dedent(f"""
        trap 'kill $EMULATOR $HEADSET 2> /dev/null' EXIT
        ip link set lo up
        ip route add 224.0.0.0/4 dev lo
        {python} -m ortho_drake.cli emulate --scenario_text "{text}" \
            > {tmp_path}/emulator.log 2>&1 &
        EMULATOR=$!
        {python} -m ortho_drake.cli emulate-headset --simulated-eyes 8 \
            --scenario_text "{text}" > {tmp_path}/headset.log 2>&1 &
        HEADSET=$!
        {python} -c "{_wait_for('UR_ROBOT_STATUS')}" || exit 11
        for i in $(seq 300); do grep -q "in a loop" {tmp_path}/headset.log && break; sleep 0.2; done
        grep -q "in a loop" {tmp_path}/headset.log || exit 12
        {python} -m ortho_drake.cli simulate --quiet --scenario_text "{text}" \
            --out {tmp_path}/hw > {tmp_path}/hardware.log 2>&1 || exit 13
        kill $HEADSET
        wait $HEADSET
    """)
    result = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True,
                            text=True, timeout=300)
    logs = {p.name: p.read_text() for p in tmp_path.glob("*.log")}
    assert result.returncode == 0, (result.returncode, result.stderr, logs)
    with np.load(tmp_path / "hw" / "trial.npz") as npz:
        t, status, gaze_cast = npz["t"], npz["gaze_status"], npz["gaze"]
        reasons, v_cmd, w = npz["safety_reasons"], npz["v_cmd"], npz["w"][:, 0]
    late = t > 0.5
    assert np.all(status[late, 0] < 0.2)  # fresh: within the supervisor's gaze timeout
    assert status[-1, 1] >= 150  # about 30 Hz for 6 s, every reading decoded
    assert status[-1, 2] == 0 and not status[late, 3:].any()  # none bad, calibrated, located
    assert not reasons[:, REASONS.index("gaze_stale")].any()
    assert np.mean(gaze_cast[late, 1]) > 0.9
    assert w.max() > 0.5 and np.abs(v_cmd).max() > 0.0  # attention gave the robot control
    # The headset drew the overlay through the run (30 Hz at most) and nothing is left.
    served = logs["headset.log"].splitlines()[-1]
    lists = int(served.split("got ")[1].split(" display")[0])
    assert 100 <= lists <= 6.0 * 30 + 10 and served.endswith("0 objects left"), served
