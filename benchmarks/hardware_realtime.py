"""How a hardware trial keeps real time against the emulated kit, measured.

    python -m benchmarks.hardware_realtime [--duration 600] [--beside-study] [--json FILE]
                                           [--setting robot] [--headset]
                                           [--realtime-priority 0] [--own-core]

Runs, inside a private network namespace it makes (``unshare -n``; root, as CI has), the
emulator (``ortho-drake emulate``: drake-ur-driver's rules, the Net F/T box) and hardware-mode
trials (``ortho-drake simulate``, the ``--setting``, robot by default: the whole 30 mm hole,
about a minute each; ``shared`` adds the simulated surgeon's eyes and the gaze pipeline; with
``--headset`` the eyes are served by the HoloLens 2 stand-in, ``ortho-drake emulate-headset``,
in a process of its own, as the kit's headset is a device of its own, and the trial reads them
over hl2ss) one after the other, each against a freshly started emulator, until ``--duration``
s have been drilled, with ``hardware.realtime_priority`` set to ``--realtime-priority`` (0: the
ordinary scheduler; the benchmark runs as root, so any priority is granted), with
``--own-core`` the trial alone on the last core and every other process on the others, and
records every ``lcmt_ur_command`` as it arrives. Prints, as JSON: each trial's own report of its
lag behind the wall clock at each 10 ms chunk (p50, p99, max; over the trials: the median p50,
the worst p99 and max), its overruns (chunks that took more than 1.5 times their simulated
time), its CPU load (the share of a core its process took while it ran) and the steal time while
it ran (the share of the machine's cores a hypervisor gave other guests), how many of its
overruns had steal counted around them (sampled every 10 ms) against the share of all such
windows that had, and what latched (the safety supervisor's stops) with the steal in the second
before, and the intervals
between the commands the trials published, from their ``utime`` (p50, p99, max, how many exceed
12 ms, each trial's first ten after its start-up check), and between their arrivals at the
benchmark's own listener (an ordinary process: its delays are in these).
With ``--beside-study`` a one-worker study runs in the same namespace the whole time, as a
loaded PC would be. Nothing leaves the namespace (LCM ``ttl=0`` on its own loopback).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

URL = "udpm://239.255.76.67:7667?ttl=0"


def _scenario(setting: str, headset: bool, priority: int) -> str:
    gaze = ", gaze: !Hl2ssGazeDriver {host: 127.0.0.1}" if headset else ""
    return (f"{{setting: {setting}, hardware: {{ur5: !LcmUr5Driver {{lcm_url: '{URL}'}}, ft: "
            f"!NetFtDriver {{address: 127.0.0.1, port: 49152}}{gaze}, "
            f"realtime_priority: {priority}}}}}")


def _listen(times: list[tuple[float, float]], stop: threading.Event) -> None:
    """Records each command's arrival here and its ``utime`` (s: when the trial published it,
    on its wall clock): this listener is an ordinary process, whose own delays are in the
    arrival times but not in the utimes."""
    import lcm

    from ortho_drake.hardware.lcmtypes.drake_ur_driver import lcmt_ur_command

    def heard(channel: str, data: bytes) -> None:
        times.append((time.time(), lcmt_ur_command.decode(data).utime * 1e-6))

    link = lcm.LCM(URL)
    link.subscribe("UR_ROBOT_COMMAND", heard)
    while not stop.is_set():
        link.handle_timeout(50)


def _sample_steal(samples: list[tuple[float, int]], stop: threading.Event) -> None:
    """The machine's steal time every 10 ms (the resolution of ``/proc/stat``'s jiffies), with
    the wall clock when read: which overruns had the hypervisor in them."""
    while not stop.is_set():
        samples.append((time.time(), _steal_jiffies()))
        time.sleep(0.01)


# An overrun is put down to the hypervisor when steal was counted in the window ending this
# long after its chunk ended and starting WINDOW[0] before (its chunk took 15 ms or more, and
# a jiffy is counted up to 10 ms after the time it stands for).
WINDOW = (0.05, 0.02)


def steal_in_windows(samples: np.ndarray, ends: np.ndarray,
                     window: tuple[float, float] = WINDOW) -> np.ndarray:
    """Steal jiffies counted from ``window[0]`` s before each of ``ends`` (unix s) to
    ``window[1]`` s after."""
    t, jiffies = samples[:, 0], samples[:, 1]
    return np.interp(ends + window[1], t, jiffies) - np.interp(ends - window[0], t, jiffies)


def _hypervisor_share(folder: Path, steal: np.ndarray, start: float, end: float) -> dict:
    """Of a trial's overruns, how many had steal in their window, against the share of all such
    windows over the trial that had; and what latched, when, with the steal in the second
    before."""
    from ortho_drake.analysis.metrics import latched

    logs = np.load(folder / "trial.npz")
    mine = steal[(steal[:, 0] >= start) & (steal[:, 0] <= end)]
    run_start = float(logs["run_start_unix"][0])
    overruns = run_start + logs["overrun_times"] + logs["overrun_lags_s"]  # when they ended
    grid = np.arange(run_start + WINDOW[0], min(end, mine[-1, 0]) - WINDOW[1],
                     sum(WINDOW))
    stops = {name: {"t_s": round(at, 3), "steal_jiffies_in_the_second_before": float(
        steal_in_windows(mine, np.array([run_start + at]), (1.0, 0.0))[0])}
        for name, at in latched(logs).items()}
    return {"overruns_with_steal": int((steal_in_windows(mine, overruns) > 0).sum()),
            "windows_with_steal": round(float((steal_in_windows(mine, grid) > 0).mean()), 4),
            "latched": stops}


def _steal_jiffies() -> int:
    """The machine's CPU time taken by its hypervisor for other guests so far (``/proc/stat``'s
    steal column, in jiffies): on a VM the part of the lags no code here can remove."""
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])


def _inside(args: argparse.Namespace) -> dict:
    """The measurement, once inside the namespace."""
    subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
    subprocess.run(["ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
    text = _scenario(args.setting, args.headset, args.realtime_priority)
    cli = [sys.executable, "-m", "ortho_drake.cli"]
    # --own-core: the trial on the last core, every other process here on the rest.
    last = os.cpu_count() - 1
    if args.own_core:
        os.sched_setaffinity(0, set(range(last)))  # inherited by all but the trial
    trial_cli = (["taskset", "-c", str(last)] if args.own_core else []) + cli
    out = Path(tempfile.mkdtemp(prefix="hardware_realtime_"))
    emulator = None
    study = None
    if args.beside_study:
        study = subprocess.Popen([*cli, "study", "-n", "30", "--workers", "1", "--quiet",
                                  "--out", str(out / "study")],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    headset = None
    if args.headset:
        # The simulated participant's eyes for as long as a trial lasts, served in a loop.
        log = open(out / "headset.log", "w")
        headset = subprocess.Popen([*cli, "emulate-headset", "--simulated-eyes", "100",
                                    "--scenario_text", text], stdout=log, stderr=log)
        deadline = time.monotonic() + 600
        while "in a loop" not in (out / "headset.log").read_text():
            if headset.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the headset stand-in did not start:\n"
                                 + (out / "headset.log").read_text())
            time.sleep(0.5)
    times, steal, stop = [], [], threading.Event()
    listener = threading.Thread(target=_listen, args=(times, stop), daemon=True)
    listener.start()
    threading.Thread(target=_sample_steal, args=(steal, stop), daemon=True).start()
    trials, drilled = [], 0.0
    try:
        while drilled < args.duration:
            # A fresh emulated world for each trial: the arm at q0, the bone not yet drilled
            # (the start-up check refuses an arm left at the bottom of the last hole).
            if emulator is not None:
                emulator.terminate()
                emulator.wait(timeout=30)
            emulator = subprocess.Popen([*cli, "emulate", "--scenario_text", text],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            time.sleep(3.0)  # the emulator's world is built
            folder = out / f"hw{len(trials)}"
            start, steal0 = time.time(), _steal_jiffies()
            trial = subprocess.run([*trial_cli, "simulate", "--quiet", "--scenario_text", text,
                                    "--out", str(folder)], capture_output=True, text=True)
            if trial.returncode != 0:
                raise SystemExit(f"hardware trial {len(trials)} failed:\n{trial.stderr}")
            summary = json.loads((folder / "summary.json").read_text())
            # The share of the machine's cores the hypervisor took while the trial ran.
            summary["steal"] = ((_steal_jiffies() - steal0) / os.sysconf("SC_CLK_TCK")
                                / ((time.time() - start) * os.cpu_count()))
            summary.update(_hypervisor_share(folder, np.array(steal), start, time.time()))
            trials.append((start, time.time(), summary))
            drilled += summary["simulated_s"]
    finally:
        stop.set()
        for process in (emulator, study, headset):
            if process is not None:
                process.terminate()
                process.wait(timeout=30)
    heard = np.array(times).reshape(-1, 2)
    gaps, arrival_gaps, first_tens = [], [], []
    for start, end, _ in trials:
        mine = heard[(heard[:, 0] >= start) & (heard[:, 0] <= end)]
        intervals = np.diff(mine[:, 1]) * 1e3
        # The start-up check's probe comes first: the run begins after the largest gap of
        # its first few hundred commands (the check ends, the run's Initialize).
        first = int(np.argmax(intervals[:300])) + 1
        gaps.append(intervals[first:])
        arrival_gaps.append(np.diff(mine[first:, 0]) * 1e3)
        first_tens.append([round(float(g), 2) for g in intervals[first:first + 10]])
    gaps, arrival_gaps = np.concatenate(gaps), np.concatenate(arrival_gaps)
    summaries = [s for _, _, s in trials]
    return {
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "setting": args.setting, "drilled_s": drilled, "trials": len(trials),
        "beside_study": args.beside_study, "headset": args.headset,
        "realtime_priority": args.realtime_priority, "own_core": args.own_core,
        "lag_ms": {"p50": 1e3 * float(np.median([s["lag_p50_s"] for s in summaries])),
                   "p99": 1e3 * max(s["lag_p99_s"] for s in summaries),
                   "max": 1e3 * max(s["max_lag_s"] for s in summaries)},
        "overruns": sum(s["overruns"] for s in summaries),
        "realtime_rate": [round(s["realtime_rate"], 4) for s in summaries],
        # Each trial's own figures: one disturbed trial shows as one, not as the run's worst.
        "per_trial": [{"lag_p99_ms": round(1e3 * s["lag_p99_s"], 2),
                       "max_lag_ms": round(1e3 * s["max_lag_s"], 2),
                       "overruns": s["overruns"], "cpu_load": round(s["cpu_load"], 3),
                       "steal": round(s["steal"], 4),
                       # Overruns with steal counted in their window (WINDOW), against the
                       # share of the trial's windows with any: the hypervisor's part.
                       "overruns_with_steal": s["overruns_with_steal"],
                       "windows_with_steal": s["windows_with_steal"],
                       "latched": s["latched"],
                       # NaN: the hole was not finished (a latched safe state stops the arm,
                       # and a loop with the arm stopped is not the one to measure).
                       "completion_time_s": s["completion_time_s"]}
                      for s in summaries],
        "commands": int(gaps.size + len(trials)),
        "command_interval_ms": {"p50": float(np.percentile(gaps, 50)),
                                "p99": float(np.percentile(gaps, 99)),
                                "max": float(gaps.max()),
                                "over_12ms": int((gaps > 12.0).sum()),
                                "first_ten": first_tens},
        "arrival_interval_ms": {"p50": float(np.percentile(arrival_gaps, 50)),
                                "p99": float(np.percentile(arrival_gaps, 99)),
                                "max": float(arrival_gaps.max())},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=600.0,
                        help="s of drilling, in whole trials (600)")
    parser.add_argument("--beside-study", action="store_true",
                        help="a one-worker study runs beside the trial")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--setting", choices=("robot", "shared"), default="robot",
                        help="the trials' setting (robot)")
    parser.add_argument("--headset", action="store_true",
                        help="shared: the eyes from the HoloLens 2 stand-in over hl2ss")
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help="hardware.realtime_priority of the trials (0: off)")
    parser.add_argument("--own-core", action="store_true",
                        help="the trial alone on the last core, everything else on the others")
    parser.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.headset and args.setting != "shared":
        parser.error("--headset: the headset's eyes are used in --setting shared only")
    if not args.inside:
        command = ["unshare", "-n", sys.executable, "-m", "benchmarks.hardware_realtime",
                   "--inside", "--duration", str(args.duration), "--setting", args.setting]
        command += ["--beside-study"] if args.beside_study else []
        command += ["--headset"] if args.headset else []
        command += ["--own-core"] if args.own_core else []
        command += ["--realtime-priority", str(args.realtime_priority)]
        command += ["--json", str(args.json)] if args.json else []
        return subprocess.run(command).returncode
    figures = _inside(args)
    text = json.dumps(figures, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
