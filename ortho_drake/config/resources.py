"""Files the package ships (``ortho_drake/data/``) and how a path given by a user finds them.

A path that exists is used as it is. One that does not but names a shipped file — by its name
(``scenarios.yaml``, ``example_gaze.csv``) or as the repository spells it
(``diagrams/scenarios.yaml``) — is the shipped file, so the README's commands work from any
folder. Anything else is an error that names the path and what was wanted.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

DATA = Path(__file__).parents[1] / "data"
SCENARIOS = DATA / "scenarios.yaml"
EXAMPLE_GAZE = DATA / "example_gaze.csv"
SHIPPED = {"scenarios.yaml": SCENARIOS, "diagrams/scenarios.yaml": SCENARIOS,
           "example_gaze.csv": EXAMPLE_GAZE}


class MissingFileError(ValueError):
    """A file a user named does not exist, or is not a file; the message says which."""


def find_file(path: str | Path, what: str) -> Path:
    """The file ``path`` refers to (see the module docstring); ``what`` names it in errors,
    e.g. ``"--scenario_file"``."""
    given = Path(path)
    if given.is_file():
        return given
    if given.exists():
        raise MissingFileError(f"{what} {str(path)!r} is not a file (a directory?)")
    shipped = SHIPPED.get(given.as_posix())
    if shipped is not None:
        return shipped
    raise MissingFileError(f"{what} {str(path)!r}: no such file (from {Path.cwd()}; shipped "
                           f"files usable by name: {', '.join(sorted(SHIPPED))})")


def project_version() -> str:
    """The installed package's version, or "unknown" in a source tree that is not installed
    (a study's rows and trial keys carry it, ``ortho-drake --version`` prints it)."""
    try:
        return version("ortho-drake")
    except PackageNotFoundError:
        return "unknown"
