"""The README's commands and CI's script must not drift apart."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _command_after(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(re.escape(marker) + r"\s*```\s*\n(.+?)\n```", text)
    assert m, f"README has no command block after {marker}"
    return m.group(1).strip()


def test_ci_runs_exactly_the_readme_test_command():
    command = _command_after("<!-- test-command -->")
    ci_lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert command in ci_lines


def test_readme_main_command_installs_and_runs_the_console_script():
    command = _command_after("<!-- main-command -->")
    assert command.startswith("python3 -m venv .venv && .venv/bin/pip install .")
    assert command.endswith(".venv/bin/ortho-drake study")
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'ortho-drake = "ortho_drake.cli:main"' in pyproject


def test_the_jobqueue_snippet_makes_a_slurm_job_for_the_study_workers():
    """The README's dask-jobqueue snippet, run up to where it would submit jobs: the sbatch
    script it makes starts one single-threaded Dask worker with the project's Python."""
    import dask
    import dask_jobqueue  # noqa: F401  (registers its configuration)

    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- jobqueue-snippet -->\s*```python\n(.+?)\n\s*```", text, re.S)
    assert m, "README has no jobqueue snippet"
    code = "\n".join(line[2:] if line.startswith("  ") else line
                     for line in m.group(1).splitlines())
    before_submitting = code[:code.index("cluster.scale")]
    namespace: dict = {}
    # Its scheduler on the loopback only (a real one listens where the nodes can reach it).
    loopback = {"host": "127.0.0.1", "dashboard_address": "127.0.0.1:0"}
    with dask.config.set({"jobqueue.slurm.scheduler-options": loopback}):
        exec(compile(before_submitting, "README jobqueue snippet", "exec"), namespace)
    cluster = namespace["cluster"]
    try:
        script = cluster.job_script()
        assert "#SBATCH" in script and "--cpus-per-task=1" in script
        assert "/home/me/ortho-drake/.venv/bin/python -m distributed.cli.dask_worker" in script
        assert "--nthreads 1" in script and "--nanny" in script  # the nanny: one BLAS thread
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    finally:
        cluster.close()
