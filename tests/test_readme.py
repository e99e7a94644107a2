"""The README's and docs' commands, links and snippets against the code and CI's script."""

import re
import shlex
from pathlib import Path

import pytest

from ortho_drake.cli import _parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]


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

    text = (ROOT / "docs" / "studies.md").read_text()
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


def _commands(page: Path) -> list[str]:
    """The ``ortho-drake ...`` lines of the page's code blocks (comments dropped, continued
    lines joined) and its inline code that is one."""
    text = page.read_text()
    found = []
    for block in re.findall(r"```[a-z]*\n(.+?)\n\s*```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith("ortho-drake "):
                found.append(line)
    prose = re.sub(r"```.+?```", "", text, flags=re.S)
    found += [c for c in re.findall(r"`(ortho-drake [^`]+)`", prose.replace("\n", " "))
              if "…" not in c and "..." not in c]
    return found


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_command_on_the_page_is_one_the_cli_takes(page):
    """Each ``ortho-drake`` command shown parses with the command line's own parser (a renamed
    option or sub-command fails here, not in a reader's terminal)."""
    parser = _parser()
    for command in _commands(page):
        words = [w for w in shlex.split(command)[1:] if not w.startswith("<")]
        if "--help" in words or "--version" in words:  # argparse answers and exits 0
            continue
        try:
            parser.parse_args(words)
        except SystemExit:
            pytest.fail(f"{page.name}: {command!r} is not a command ortho-drake takes")


def test_the_pages_have_commands_to_check():
    assert sum(len(_commands(page)) for page in PAGES) >= 30


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_on_the_page_exists(page):
    text = page.read_text()
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{page.name}: link to {target} ({path} does not exist)"


def test_the_readme_is_a_guide():
    """The README stays a guide: what it is, the quick start, the study, a paragraph per topic
    linking its page; the topics' detail lives in docs/."""
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 300
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert f"docs/{page.name}" in "\n".join(lines), f"the README does not link {page.name}"


def test_the_performance_page_holds_one_table_written_by_the_benchmark(tmp_path):
    """The page's table is one run's, between the marks `python -m benchmarks --markdown`
    writes it into; writing again replaces it, and a page without the marks is refused."""
    import sys

    sys.path.insert(0, str(ROOT))
    try:
        from benchmarks.__main__ import MARKS, write_markdown
    finally:
        sys.path.remove(str(ROOT))
    page = (ROOT / "docs" / "performance.md").read_text()
    assert page.count(MARKS[0]) == 1 and page.count(MARKS[1]) == 1
    table = page[page.index(MARKS[0]):page.index(MARKS[1])]
    assert re.search(r"Measured \d{4}-\d\d-\d\d \d\d:\d\d on \d+ cores", table)
    assert table.count("\n| ") >= 10
    copy = tmp_path / "p.md"
    copy.write_text(f"intro\n{MARKS[0]}\nold\n{MARKS[1]}\nafter\n")
    write_markdown(copy, "| new |")
    assert copy.read_text() == f"intro\n{MARKS[0]}\n| new |\n{MARKS[1]}\nafter\n"
    copy.write_text("no marks\n")
    with pytest.raises(SystemExit, match="needs a <!-- benchmarks --> line"):
        write_markdown(copy, "| new |")
