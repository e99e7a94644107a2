"""Progress bars on the terminal (tqdm), for the runs that take longer than a few seconds.

A bar is drawn on stderr when it is a terminal and the user did not ask for ``--quiet``; it
shows the count, the elapsed and the estimated remaining time.
"""

from __future__ import annotations

import sys

from tqdm import tqdm


def wanted(quiet: bool) -> bool:
    """Whether a command line run draws progress: stderr is a terminal and not ``--quiet``."""
    return not quiet and sys.stderr.isatty()


def bar(total: float, desc: str, unit: str, show: bool) -> tqdm:
    """A bar to ``total`` (drawn at once, at 0, if ``show``; silent otherwise)."""
    return tqdm(total=total, desc=desc, unit=unit, disable=not show, file=sys.stderr,
                dynamic_ncols=True, mininterval=0.5,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} {unit} "
                           "[{elapsed} elapsed, {remaining} left]")
