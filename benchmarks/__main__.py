"""Prints (and writes) a JSON object of speed figures with their targets.

    python -m benchmarks [--out benchmarks/results.json] [--quick] [--timers]
                         [--markdown docs/performance.md]

Figures (median of repeats, with min and max):
1. real-time factor of the full shared-control Diagram (default scenario, 60 s simulated) and of
   the bare reference (the UR5 plant at the same step with Drake's C++ joint controller and a
   constant command: no Python system); their cost ratio; simulator steps per simulated second;
2. cost per 1 kHz tick of the interaction path (shared impedance controller update, allocation
   weight, affine map), mean / p50 / p99 in microseconds;
3. GMM refit time at the configured history, 30 Hz and 90 Hz gaze: warm-started (every
   second) and fresh (the first fit, and after a one-cluster fit);
4. ray cast per gaze sample against the default scene, with its triangle count;
5. study throughput, trials per minute with 1 worker and with 2 (a short study).
With ``--markdown FILE`` the figures are also written as one table, with the machine and the
date, between FILE's ``<!-- benchmarks -->`` and ``<!-- /benchmarks -->`` lines (the
performance page). With ``--timers``, the cost of every Python system callback per simulated
millisecond, in all and its own, and what the rest of the trial costs (benchmarks/timers.py).
Targets (2-core machine): cost <= 3x the bare reference, 1000 steps per simulated second;
1 kHz path p99 <= 100 us;
GMM refit <= 5 ms; ray cast <= 200 us on >= 20k triangles; 2 workers >= 1.8x 1 worker.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "repeats": len(values)}


def machine() -> dict:
    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cores": os.cpu_count(), "cpu": model, "python": platform.python_version()}


def bare_reference(scenario) -> object:
    """The UR5 plant at the trial's 1 ms step with its C++ joint controller and a constant
    command: no Python system at all (what the full Diagram's cost is compared with)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource, Saturation

    from ortho_drake.builders.station import add_ur5_plant
    from ortho_drake.models.ur5 import EFFORT_LIMITS, add_ur5, kinematic_ur5
    from ortho_drake.patient.geometry import task_geometry
    from ortho_drake.systems.station.ur5_joint_controller import JointController

    builder = DiagramBuilder()
    plant, _ = add_ur5_plant(builder, scenario.robot.time_step)
    instance = add_ur5(plant)
    plant.Finalize()
    q0 = task_geometry(scenario).q0
    plant.SetDefaultPositions(instance, q0)
    w = scenario.robot.tracking_bandwidth
    control = builder.AddSystem(JointController(kinematic_ur5(), 3 * w * w, w**3, 3 * w,
                                                scenario.robot.time_step))
    desired = builder.AddSystem(ConstantVectorSource(np.r_[q0, np.zeros(6)]))
    acceleration = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    effort = np.array(EFFORT_LIMITS)
    clip = builder.AddSystem(Saturation(-effort, effort))
    builder.Connect(plant.get_state_output_port(instance),
                    control.GetInputPort("estimated_state"))
    builder.Connect(desired.get_output_port(), control.GetInputPort("desired_state"))
    builder.Connect(acceleration.get_output_port(), control.GetInputPort("desired_acceleration"))
    builder.Connect(control.GetOutputPort("generalized_force"), clip.get_input_port())
    builder.Connect(clip.get_output_port(), plant.get_actuation_input_port(instance))
    return builder.Build()


def real_time_factor(duration: float, repeats: int) -> dict:
    """The full shared-control trial against the bare reference, in the same process; and the
    simulator steps per simulated second of the trial."""
    from pydrake.systems.analysis import Simulator

    from ortho_drake.builders.simulation import simulate
    from ortho_drake.builders.trial import build_trial, simulate_trial
    from ortho_drake.config.scenario import load_scenario

    s = load_scenario(scenario_text="{setting: shared}")
    full, bare = [], []
    for _ in range(repeats):
        trial = build_trial(s)
        t0 = time.perf_counter()
        simulate_trial(trial, s, duration)
        full.append(duration / (time.perf_counter() - t0))
        sim = Simulator(bare_reference(s))
        sim.Initialize()
        t0 = time.perf_counter()
        sim.AdvanceTo(duration)
        bare.append(duration / (time.perf_counter() - t0))
    steps = simulate(build_trial(s).diagram, s, 2.0).get_num_steps_taken() / 2.0
    f, b = _stats(full), _stats(bare)
    return {"full_diagram_rtf": f, "bare_reference_rtf": b, "simulated_s": duration,
            "cost_ratio_full_over_bare": b["median"] / f["median"],
            "full_us_per_simulated_ms": 1e3 / f["median"],
            "simulator_steps_per_simulated_s": steps}


def callback_costs(duration: float) -> dict:
    """The timer harness on one shared-control trial (benchmarks/timers.py): the trial's cost,
    the Python callbacks' own share of it, the rest (Drake's C++ systems and its per-step work,
    and the calls into the callbacks), and the table of callbacks."""
    from benchmarks import timers

    timers.install()
    from ortho_drake.builders.trial import build_trial, simulate_trial
    from ortho_drake.config.scenario import load_scenario

    s = load_scenario(scenario_text="{setting: shared}")
    trial = build_trial(s)
    t0 = time.perf_counter()
    simulate_trial(trial, s, duration)
    trial_us = (time.perf_counter() - t0) / duration * 1e3
    table = timers.table(duration)
    python_us = sum(row["own_us_per_sim_ms"] for row in table)
    return {"trial_us_per_sim_ms": trial_us, "python_own_us_per_sim_ms": python_us,
            "rest_us_per_sim_ms": trial_us - python_us, "callbacks": table}


def interaction_path(ticks: int) -> dict:
    """One 1 kHz tick of the path, each stage the system the trial runs, with inputs that
    change each tick: the weight (eq. 2, C++ ``AllocationWeight``) evaluated, the
    controller's discrete update (eq. 9 with the feedback filter, C++) forced, and the affine
    map (eq. 3, C++ ``HapticToRobotMap``) evaluated; the inputs written from Python."""
    from ortho_drake.config.scenario import Scenario
    from ortho_drake.patient.geometry import task_geometry
    from ortho_drake.systems.controller.affine_map import HapticToRobotMap
    from ortho_drake.systems.controller.shared_impedance import SharedImpedanceController
    from ortho_drake.systems.controller.weight import AllocationWeight

    s = Scenario()
    ctrl = SharedImpedanceController(s.haptic)
    weight, amap = AllocationWeight(s.attention), HapticToRobotMap(task_geometry(s))
    cc, wc, mc = (system.CreateDefaultContext() for system in (ctrl, weight, amap))
    ports = [ctrl.GetInputPort(n) for n in ("w", "f_sensor_T", "x_Th", "xdot_Th")]
    values = [p.FixValue(cc, np.zeros(p.size())) for p in ports]  # updated in place below
    alpha = weight.get_input_port().FixValue(wc, [0.0])
    x_map = amap.get_input_port().FixValue(mc, np.zeros(3))
    w_port, p_port = weight.get_output_port(), amap.GetOutputPort("X_WD_des")
    discrete = ctrl.AllocateDiscreteVariables()
    rng = np.random.default_rng(0)
    xs = rng.normal(0, 1e-3, (ticks, 3))
    times = []
    for k in range(ticks):
        x = xs[k]
        t0 = time.perf_counter()
        alpha.GetMutableData().get_mutable_value().SetAtIndex(0, 0.6 + 1e-6 * k)
        w = w_port.Eval(wc)
        values[0].GetMutableData().get_mutable_value().SetFromVector(w)
        values[2].GetMutableData().get_mutable_value().SetFromVector(x)
        ctrl.CalcForcedDiscreteVariableUpdate(cc, discrete)
        x_map.GetMutableData().get_mutable_value().SetFromVector(x)
        p_port.Eval(mc)
        times.append((time.perf_counter() - t0) * 1e6)
    times = np.array(times[100:])
    return {"mean_us": float(times.mean()), "p50_us": float(np.percentile(times, 50)),
            "p99_us": float(np.percentile(times, 99)), "ticks": int(len(times))}


def supervisor_tick(ticks: int) -> dict:
    """One 1 kHz tick of the safety supervisor's rules (``SupervisorLaw``: the packed input,
    the compiled step, the state written), with the handle moving each tick."""
    from ortho_drake.config.scenario import Scenario
    from ortho_drake.patient.geometry import task_geometry
    from ortho_drake.systems.controller.safety import FRESH, INPUTS, SafetySupervisor

    s = Scenario()
    geometry = task_geometry(s)
    supervisor = SafetySupervisor.for_scenario(s, geometry, watch_gaze=True)
    law = supervisor.law
    context = law.CreateDefaultContext()
    healthy = {"ur5.q_measured": geometry.q0, **FRESH}
    u = np.concatenate([np.asarray(healthy.get(name, np.zeros(size)), float)
                        for name, size in INPUTS])
    value = law.get_input_port().FixValue(context, u)
    xs = np.random.default_rng(0).normal(0, 1e-3, (ticks, 3))
    times = []
    for k in range(ticks):
        u[:3] = xs[k]
        t0 = time.perf_counter()
        value.GetMutableData().get_mutable_value().SetFromVector(u)
        # (its update is a periodic event: a "forced" update would not run it)
        law.EvalUniquePeriodicDiscreteUpdate(context)
        times.append((time.perf_counter() - t0) * 1e6)
    times = np.array(times[100:])
    return {"mean_us": float(times.mean()), "p50_us": float(np.percentile(times, 50)),
            "p99_us": float(np.percentile(times, 99)), "ticks": int(len(times))}


def gmm_refit(repeats: int) -> dict:
    from ortho_drake.builders.attention_pipeline import run_gaze_only
    from ortho_drake.config.scenario import load_scenario
    from ortho_drake.gaze.fixation import OnlineFixationSegmenter

    out = {}
    for rate in (30.0, 90.0):
        s = load_scenario(scenario_text=f"{{eye_tracker: {{rate: {rate}}}}}")
        logs = run_gaze_only(s, s.segmenter.history + 1.0)
        seg = OnlineFixationSegmenter(s.segmenter)
        g = logs["gaze"]
        for row in g:
            seg.push(float(row[0]), row[6:9], row[1] > 0.5)
        times, fresh = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            seg._refit()
            times.append((time.perf_counter() - t0) * 1e3)
        warm = seg.model
        for _ in range(repeats):
            seg.model = None  # as at the first fit: started afresh
            t0 = time.perf_counter()
            seg._refit()
            fresh.append((time.perf_counter() - t0) * 1e3)
        seg.model = warm
        out[f"{int(rate)}Hz_ms"] = _stats(times)
        out[f"{int(rate)}Hz_fresh_ms"] = _stats(fresh)
        out[f"{int(rate)}Hz_history_samples"] = len(seg.history)
    return out


def ray_cast(casts: int) -> dict:
    from ortho_drake.config.scenario import Scenario
    from ortho_drake.gaze.scene import GazeScene
    from ortho_drake.patient.geometry import task_geometry

    s = Scenario()
    scene = GazeScene(s.scene, task_geometry(s))
    eye = np.array(s.scene.p_R_eye)
    rng = np.random.default_rng(1)
    targets = scene.X_RTh.translation() + rng.normal(0, 0.15, (casts, 3))
    times = []
    for p in targets:
        t0 = time.perf_counter()
        scene.cast(eye, p - eye, np.zeros(3))
        times.append((time.perf_counter() - t0) * 1e6)
    return {"per_sample_us": _stats(times), "triangles": scene.triangle_count}


def study_throughput() -> dict:
    from ortho_drake.config.scenario import load_scenario
    from ortho_drake.study.study import run_trials

    s = load_scenario(scenario_text=(
        "{haptic: {v_drill: 0.003}, protocol: {target_depth: 0.01, distraction_depth: 0.004, "
        "distraction_duration: 5.0}, population: {preferred_speed: {mean: 0.0045, sd: 0.0005, "
        "lo: 0.003, hi: 0.006}}}"))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for workers in (1, 2):
            t0 = time.perf_counter()
            rows = run_trials(s, 2, Path(d) / str(workers), workers=workers).rows
            out[f"{workers}_worker_trials_per_min"] = len(rows) / (time.perf_counter() - t0) * 60
    out["speedup_2_over_1"] = out["2_worker_trials_per_min"] / out["1_worker_trials_per_min"]
    return out


MARKS = ("<!-- benchmarks -->", "<!-- /benchmarks -->")


def markdown(result: dict) -> str:
    """The figures of one run as the performance page's table, with its machine and date."""
    rt, ip, sv = result["real_time"], result["interaction_path_1kHz"], result["supervisor_1kHz"]
    gm, rc, st = result["gmm_refit"], result["ray_cast"], result["study_throughput"]
    ok = result["targets"]

    def mark(key: str) -> str:
        return "met" if ok[key] else "**missed**"

    def span(f: dict, fmt: str = ".2f") -> str:
        return f"{f['median']:{fmt}} ({f['min']:{fmt}}–{f['max']:{fmt}}, {f['repeats']} runs)"

    m = result["machine"]
    rows = [
        ("full shared-control trial, real-time factor", span(rt["full_diagram_rtf"]), "—"),
        ("… its cost per simulated ms", f"{rt['full_us_per_simulated_ms']:.0f} µs", "—"),
        ("bare reference (UR5 plant + C++ joint controller), real-time factor",
         span(rt["bare_reference_rtf"], ".1f"), "—"),
        ("cost of the trial over the bare reference", f"{rt['cost_ratio_full_over_bare']:.1f}×",
         f"≤ 3× — {mark('cost_le_3x_bare')}"),
        ("simulator steps per simulated second", f"{rt['simulator_steps_per_simulated_s']:.1f}",
         f"1000 — {mark('steps_1000_per_s')}"),
        ("1 kHz interaction path (weight, impedance law, affine map), mean / p50 / p99",
         f"{ip['mean_us']:.0f} / {ip['p50_us']:.0f} / {ip['p99_us']:.0f} µs",
         f"p99 ≤ 100 µs — {mark('path_p99_le_100us')}"),
        ("safety supervisor tick, mean / p50 / p99",
         f"{sv['mean_us']:.0f} / {sv['p50_us']:.0f} / {sv['p99_us']:.0f} µs", "—"),
        (f"GMM refit, warm, 30 Hz ({gm['30Hz_history_samples']} samples) / 90 Hz "
         f"({gm['90Hz_history_samples']})",
         f"{gm['30Hz_ms']['median']:.1f} / {gm['90Hz_ms']['median']:.1f} ms",
         f"≤ 5 ms — {mark('gmm_refit_le_5ms')}"),
        ("GMM fit afresh, 30 Hz / 90 Hz",
         f"{gm['30Hz_fresh_ms']['median']:.1f} / {gm['90Hz_fresh_ms']['median']:.1f} ms", "—"),
        (f"ray cast per gaze sample ({rc['triangles']:,} triangles)",
         f"{rc['per_sample_us']['median']:.0f} µs",
         f"≤ 200 µs — {mark('ray_cast_le_200us_on_20k')}"),
        ("study throughput, 1 / 2 workers (short trials)",
         f"{st['1_worker_trials_per_min']:.1f} / {st['2_worker_trials_per_min']:.1f} trials/min "
         f"(×{st['speedup_2_over_1']:.2f})", f"≥ 1.8× — {mark('two_workers_ge_1_8x')}"),
    ]
    lines = [f"Measured {result['date']} on {m['cores']} cores, \"{m['cpu']}\", Python "
             f"{m['python']} (`python -m benchmarks --markdown docs/performance.md`; medians, "
             "with min–max where repeated).", "", "| figure | measured | target |",
             "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def write_markdown(path: Path, table: str) -> None:
    """Replaces what is between the page's two marks with ``table``."""
    text = path.read_text()
    begin, end = (text.find(mark) for mark in MARKS)
    if begin < 0 or end < begin:
        raise SystemExit(f"--markdown {path}: needs a {MARKS[0]} line and a {MARKS[1]} line "
                         "after it, where the table goes")
    path.write_text(text[:begin + len(MARKS[0])] + "\n" + table + "\n" + text[end:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results.json"))
    parser.add_argument("--quick", action="store_true", help="fewer repeats, 10 s simulated")
    parser.add_argument("--timers", action="store_true",
                        help="also time every Python system callback (a separate trial)")
    parser.add_argument("--markdown", type=Path, default=None,
                        help="also write the figures as the table of this page")
    args = parser.parse_args()
    quick = args.quick
    result = {"machine": machine(), "date": time.strftime("%Y-%m-%d %H:%M")}
    result["real_time"] = real_time_factor(10.0 if quick else 60.0, 1 if quick else 3)
    result["interaction_path_1kHz"] = interaction_path(2000 if quick else 20000)
    result["supervisor_1kHz"] = supervisor_tick(2000 if quick else 20000)
    result["gmm_refit"] = gmm_refit(5 if quick else 20)
    result["ray_cast"] = ray_cast(500 if quick else 5000)
    result["study_throughput"] = study_throughput()
    if args.timers:
        result["callbacks"] = callback_costs(10.0)
    rt, ip, gm, rc = (result["real_time"], result["interaction_path_1kHz"], result["gmm_refit"],
                      result["ray_cast"])
    result["targets"] = {
        "cost_le_3x_bare": rt["cost_ratio_full_over_bare"] <= 3,
        "steps_1000_per_s": rt["simulator_steps_per_simulated_s"] <= 1000,
        "path_p99_le_100us": ip["p99_us"] <= 100,
        "gmm_refit_le_5ms": max(gm["30Hz_ms"]["median"], gm["90Hz_ms"]["median"]) <= 5,
        "ray_cast_le_200us_on_20k": rc["per_sample_us"]["median"] <= 200
        and rc["triangles"] >= 20000,
        "two_workers_ge_1_8x": result["study_throughput"]["speedup_2_over_1"] >= 1.8,
    }
    text = json.dumps(result, indent=2)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    if args.markdown is not None:
        write_markdown(args.markdown, markdown(result))


if __name__ == "__main__":
    main()
