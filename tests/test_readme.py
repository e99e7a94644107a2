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
