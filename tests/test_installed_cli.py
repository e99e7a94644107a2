"""The README's mistakes and a new user's, typed at the installed ``ortho-drake`` command (the
console script pip wrote, each in a process of its own, as a shell runs it): every one exit 2,
one line on stderr naming what is wrong, no traceback, nothing written, before anything runs.

The in-process tests (test_mistakes.py, test_cli.py, test_ct.py) check the messages in detail;
this one checks that nothing between the shell and ``main`` (the entry point, imports, native
libraries printing to stderr, interpreter shutdown) adds a traceback or a second line.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nibabel
import numpy as np
import pytest
from test_ct import _write_dicom_series

BINARY = bytes(range(128, 256)) * 4
EPOCH_CSV = ("timestamp,valid,head_px,head_py,head_pz,head_qw,head_qx,head_qy,head_qz,"
             "origin_x,origin_y,origin_z,dir_x,dir_y,dir_z\n"
             + "".join(f"{1.7e9 + 0.1 * i},1,0,0,0,1,0,0,0,0,0,0,0,0,1\n" for i in range(20)))


def _command() -> str:
    """The installed console script, next to this interpreter (a venv's bin/)."""
    found = shutil.which("ortho-drake", path=str(Path(sys.executable).parent))
    assert found, f"no ortho-drake script beside {sys.executable}: the package is not installed"
    return found


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _files(folder: Path) -> dict[str, Path]:
    """The damaged and odd files the mistakes use."""
    hu = np.random.default_rng(0).integers(-1000, 2000, (32, 32, 16)).astype(np.int16)
    files = {"bin": folder / "some.bin"}
    files["bin"].write_bytes(BINARY)
    for name in ("scan.nii.gz", "scan.nii"):
        whole = folder / name
        nibabel.save(nibabel.Nifti1Image(hu, np.diag([0.5, 0.5, 1.0, 1.0])), str(whole))
        cut = folder / f"cut_{name}"
        cut.write_bytes(whole.read_bytes()[:len(whole.read_bytes()) * 2 // 3])
        files[f"cut_{name}"] = cut
    zero = folder / "zero_affine.nii"
    header = nibabel.Nifti1Image(hu, np.eye(4)).header
    for row in ("srow_x", "srow_y", "srow_z"):
        header[row] = 0.0
    header["sform_code"], header["qform_code"] = 1, 0
    nibabel.save(nibabel.Nifti1Image(hu, None, header=header), str(zero))
    files["zero_affine"] = zero
    series = folder / "series"
    series.mkdir()
    _write_dicom_series(series, hu[:6, :5, :4].astype(np.float32), (0.8, 0.7), 1.5,
                        (10.0, 20.0, 30.0))
    (series / "slice2.dcm").write_bytes((series / "slice2.dcm").read_bytes()[:-30])
    files["series"] = series
    files["epoch_csv"] = folder / "epoch.csv"
    files["epoch_csv"].write_text(EPOCH_CSV)
    files["folder"] = folder
    return files


def _patient(path: Path) -> list[str]:
    return ["patient", "--scenario_text", f"{{patient: {{ct: '{path}'}}}}"]


UDP = "'udp://239.255.76.67:7667?ttl=0'"
MISTAKES = [  # (argv, what the one line says); {name} is a file of _files
    (["simulate", "--scenario_text", "{seed: -1}"], "seed = -1: must be a non-negative integer"),
    (["simulate", "--scenario_text", "{simulator: {integration_scheme: rk5}}"],
     "simulator.integration_scheme = 'rk5': must be one of"),
    (["simulate", "--scenario_text", "{patient: {density_intercept: .nan}}"],
     "patient.density_intercept = nan: must be a finite number"),
    (["simulate", "--scenario_text", "{patient: {bone_threshold: .nan}}"],
     "patient.bone_threshold = nan: must be a finite number"),
    (["simulate", "--scenario_text", "{robot: {q_nominal: [.nan, -1.9, -1.6, -1.2, 1.57, 0]}}"],
     "robot.q_nominal[0] = nan: must be a finite number"),
    (["simulate", "--scenario_file", "{bin}", "--scenario_name", "x"],
     "not a text (YAML) file"),
    (["haptic-demo", "--setting", "schedule", "--scenario_text",
      "{demo: {w_times: [0.0, .nan, 40.0]}}"], "demo.w_times[1] = nan: must be a finite number"),
    ("cut_scan.nii.gz", "its voxels cannot be read, the file is truncated or damaged"),
    ("cut_scan.nii", "its voxels cannot be read, the file is truncated or damaged"),
    ("zero_affine", "affine (voxel to patient) is singular or not finite"),
    ("series", "slice2.dcm': its pixels cannot be decoded"),
    (["simulate", "--setting", "shared", "--scenario_text", "{gaze_replay: '{epoch_csv}'}"],
     "no sample falls in it"),
    (["sweep", "--spec", "{bin}"], "not a text (YAML) file"),
    (["study", "--scheduler", "tcp://127.0.0.1:{port}"], "cannot connect to a Dask scheduler"),
    (["study", "--scheduler", "http://127.0.0.1:8787"], "not a Dask scheduler address"),
    (["faults", "--workers", "0"], "argument --workers: 0: must be at least 1"),
    (["emulate", "--scenario_text", f"{{hardware: {{ur5: !LcmUr5Driver {{lcm_url: {UDP}}}, "
      "ft: !NetFtDriver {}}}"], "the scheme must be one of"),
    (["reset", "--scenario_text", f"{{hardware: {{operator: {{lcm_url: {UDP}}}}}}}"],
     "the scheme must be one of"),
    # The also-seens and the README's Errors table.
    (["sweep", "--vary", "attention.T=1", "--vary", "attention.T=2"],
     "attention.T is varied twice (also in --vary 'attention.T=1')"),
    (["simulate", "--scenario_text", "{simulator: {target_realtime_rate: -1}}"],
     "simulator.target_realtime_rate = -1.0: must be >= 0"),
    (["simulate", "--scenario_text", "{hapitc: {k_x: 100}}"], "did you mean 'haptic'?"),
    (["simulate", "--scenario_text", "{haptic: {k_x: [1, 2}"], "YAML syntax error"),
    (["simulate", "--scenario_text", "{haptic: {k_x: -1}}"], "haptic.k_x = -1.0: must be >= 0"),
    (["simulate", "--scenario_file", "nope.yaml", "--scenario_name", "x"],
     "scenario file 'nope.yaml': no such file"),
    (["simulate", "--scenario_file", "{folder}", "--scenario_name", "x"], "is not a file"),
    (["simulate", "--scenario_name", "human_lumbar"], "needs a scenario file to look it up in"),
    (["simulate", "--scenario_file", "diagrams/scenarios.yaml", "--scenario_name", "lumbar"],
     "scenario name 'lumbar' not in"),
    (["simulate", "--setting", "shared", "--scenario_text", "{gaze_replay: no.csv}"],
     "no such file"),
    (["simulate", "--setting", "robotic"], "setting = 'robotic': must be one of"),
    (["simulate", "--out", "{bin}/out"], "is a file, not a folder"),
    (["study", "-n", "0"], "participants = 0: the study needs at least 1"),
    (["simulate", "--scenario_text", "{faults: [{kind: ft_glitch}]}"],
     "faults[0].kind = 'ft_glitch': must be one of"),
    (["faults", "--only", "ft_glitch"], "--only 'ft_glitch': not a campaign fault"),
    (["sweep", "--vary", "attention.alpha0"], "expected FIELD=V1,V2"),
    (["simulate", "--scenario_text", "{tool: {calibration: nope.yaml}}"],
     "tool.calibration = 'nope.yaml': cannot be read"),
]


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONWARNINGS": "default"}  # a warning would show as a second line
    env.pop("DASK_SCHEDULER_ADDRESS", None)
    return subprocess.run([_command(), *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def test_every_mistake_at_the_installed_command_is_one_line_and_exit_2(tmp_path):
    files = _files(tmp_path)
    cases = []
    for i, (argv, says) in enumerate(MISTAKES):
        argv = _patient(files[argv]) if isinstance(argv, str) else argv
        names = {"port": str(_free_port()), **{k: str(v) for k, v in files.items()}}
        for name, value in names.items():
            argv = [a.replace("{" + name + "}", value) for a in argv]
        if "--out" not in argv:
            argv += ["--out", str(tmp_path / f"out{i}")]
        cases.append((argv, says, tmp_path / f"out{i}"))
    repo = Path(__file__).resolve().parents[1]  # diagrams/scenarios.yaml as the README types it
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
        done = list(pool.map(lambda case: _run(case[0], repo), cases))
    wrong = []
    for (argv, says, out), result in zip(cases, done, strict=True):
        lines = result.stderr.strip().splitlines()
        ok = (result.returncode == 2 and says in result.stderr and "Traceback" not in
              result.stderr and not out.exists()
              and (len(lines) == 1 or (len(lines) > 1 and lines[0].startswith("usage:"))))
        if not ok:
            wrong.append(f"{argv}: exit {result.returncode}, stderr {result.stderr!r}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("argv", [["--version"], ["simulate", "--help"]])
def test_the_installed_command_answers(argv, tmp_path):
    result = _run(argv, tmp_path)
    assert result.returncode == 0 and result.stdout.strip(), result.stderr
