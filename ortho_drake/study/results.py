"""A batch of trials' results, written as each trial finishes, so an interrupted run resumes.

The output folder holds ``trials.csv`` — a tidy table, one row per trial: its key, the project
version, every varied field (a sweep's), participant, setting, order, seed, the metrics, the
simulated and the wall time, and the path of its logs — and ``trials/<name>.npz`` beside it.
A row is appended only after its logs are on disk, so a row always means a complete trial.

A trial's key is a hash of its full scenario (after the participant's draws, with its own seed)
and the project version: a rerun with the same arguments finds every finished trial by its key
and skips it; a changed field, seed or version makes a different trial. ``scenario.yaml``
records the base scenario the folder's trials came from; a run with another base scenario into
the same folder is refused rather than mixing the two.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import yaml

from ortho_drake.analysis.metrics import METRICS
from ortho_drake.builders.logs import write_npz
from ortho_drake.config.resources import project_version

TABLE = "trials.csv"
BASE = "scenario.yaml"
# The files of the folder this project wrote (one name a line): only these are ever replaced
# or removed (--fresh). A scenario.yaml of the user's own in --out is never touched.
MANIFEST = ".ortho-drake-files"
# How each column reads back: text, integers, floats; any other column is a varied field,
# written as JSON (empty where a trial did not vary it: read as None).
TEXT = ("key", "version", "setting", "log")
INTEGER = ("participant", "order", "seed")
FLOAT = (*METRICS, "sim_time_s", "wall_s")


def trial_key(scenario_text: str) -> str:
    """The trial's key: SHA-256 of its scenario YAML and the project version (hex)."""
    return hashlib.sha256(f"{project_version()}\n{scenario_text}".encode()).hexdigest()


class ResultsError(ValueError):
    """The output folder cannot take this run's results; the message says why."""


def _cell(column: str, value) -> str:
    if column not in (*TEXT, *INTEGER, *FLOAT):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _parse(column: str, text: str):
    if column in TEXT:
        return text
    if column in INTEGER:
        return int(text)
    if column in FLOAT:
        return float(text)
    return json.loads(text) if text != "" else None


def _written_here(out_dir: Path) -> set[str]:
    try:
        return set((out_dir / MANIFEST).read_text().split())
    except OSError:
        return set()


def _record(out_dir: Path, name: str) -> None:
    """Adds ``name`` to the folder's manifest (written whole, then renamed)."""
    names = _written_here(out_dir)
    if name not in names:
        partial = out_dir / (MANIFEST + ".partial")
        partial.write_text("".join(f"{n}\n" for n in sorted(names | {name})))
        os.replace(partial, out_dir / MANIFEST)


def _ours(out_dir: Path, name: str) -> bool:
    """Whether the project wrote ``out_dir/name``: listed in the manifest, or (a folder of a
    version before the manifest) a dump of one whole scenario as this project writes it."""
    if name in _written_here(out_dir):
        return True
    if name != BASE:
        return False
    try:
        data = yaml.safe_load((out_dir / name).read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(data, dict) and {"seed", "setting", "hardware", "simulator"} <= set(data)


def _whole(path: Path) -> bool:
    """Whether a trial's .npz is complete (its zip directory, written last, reads back)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return archive.testzip() is None
    except (OSError, zipfile.BadZipFile, EOFError):
        return False


class ResultsTable:
    """The trials already in ``out_dir`` (by key), and the writer of new ones."""

    def __init__(self, out_dir: Path, base_text: str, fresh: bool = False):
        self.out_dir = Path(out_dir)
        self.path = self.out_dir / TABLE
        base = self.out_dir / BASE
        if base.exists() and not _ours(self.out_dir, BASE):
            raise ResultsError(
                f"--out {str(self.out_dir)!r} holds a {BASE} this project did not write (your "
                "own scenario file?): it is never replaced or removed; give another --out")
        if fresh:  # (the base, if there, is the project's: checked above)
            for stale in (self.path, base):
                stale.unlink(missing_ok=True)
        if base.exists() and base.read_text() != base_text:
            raise ResultsError(
                f"--out {str(self.out_dir)!r} holds trials of another base scenario (its "
                f"{BASE} differs from this run's); give another --out, or --fresh to replace "
                "them")
        self.rows: dict[str, dict] = {}
        self.dropped: list[str] = []  # what a torn table or log lost (the rerun redoes it)
        if self.path.exists():
            self._recover()
        # Written with the first trial: a run that fails before any (a scheduler that cannot
        # be reached) leaves the folder as it was.
        self.base, self.base_text = base, base_text

    def _recover(self) -> None:
        """Reads the table, keeping every complete row whose log is whole: a crash (power
        loss, a full disk) mid-write leaves at most a torn last line and a log being written
        (``.partial``, never renamed); those are dropped, said in ``dropped``, and the table
        is rewritten without them so new rows append to a clean file."""
        text = self.path.read_bytes().decode("utf-8", errors="replace")
        lines = text.splitlines(keepends=True)
        torn = bool(lines) and not lines[-1].endswith("\n")
        complete = lines[:-1] if torn else lines
        if not complete:  # not even the header survived
            self.dropped.append(f"{self.path.name}: its header was cut short")
            self.rewrite([])
            return
        reader = csv.reader(complete)
        header = next(reader)
        if "key" not in header:
            raise ResultsError(
                f"{self.path}: not a table of trials by key (no 'key' column: an earlier "
                "version's output, or another file); give another --out, or --fresh to "
                "replace it")
        if torn:
            self.dropped.append(f"{self.path.name}: a row cut short at the end")
        for number, cells in enumerate(reader, start=2):
            if len(cells) != len(header):
                self.dropped.append(f"{self.path.name} line {number}: {len(cells)} cells, "
                                    f"the header has {len(header)}")
                continue
            row = dict(zip(header, cells, strict=True))
            try:
                parsed = {k: _parse(k, v) for k, v in row.items()}
            except (ValueError, TypeError) as e:
                self.dropped.append(f"{self.path.name} line {number}: cannot be read ({e})")
                continue
            if not _whole(self.out_dir / parsed.get("log", "")):
                self.dropped.append(f"{parsed.get('log')}: missing or cut short")
                continue
            self.rows[parsed["key"]] = parsed
        if self.dropped:
            self.rewrite([])

    def done(self, key: str) -> bool:
        return key in self.rows

    def add(self, row: dict, logs: dict[str, np.ndarray]) -> None:
        """Writes the trial's logs to ``row["log"]`` (a path in the folder), then appends its
        row. A new column (e.g. a field varied in a later sweep into the same folder) rewrites
        the table with it."""
        if not self.base.exists():
            _record(self.out_dir, BASE)
            partial = self.base.with_name(BASE + ".partial")
            partial.write_text(self.base_text)
            os.replace(partial, self.base)
        log = self.out_dir / row["log"]
        partial = log.with_name(log.name + ".partial")
        write_npz(partial, logs)
        os.replace(partial, log)  # a log is never seen half written
        self.rows[row["key"]] = row
        columns = self._columns()
        if self.path.exists() and self._header() == columns:
            with open(self.path, "a", newline="") as f:
                csv.writer(f).writerow(self._cells(row, columns))
                f.flush()
                os.fsync(f.fileno())
        else:
            self.rewrite(list(self.rows.values()))

    def rewrite(self, rows: list[dict]) -> None:
        """The table with every known trial, ``rows`` first in their order (the run's trials,
        sorted), then any other trial the folder held."""
        keys = {r["key"] for r in rows}
        ordered = list(rows) + [r for k, r in self.rows.items() if k not in keys]
        if not ordered:  # nothing kept: no table (a header alone would have no columns)
            self.path.unlink(missing_ok=True)
            return
        columns = self._columns()
        partial = self.path.with_name(TABLE + ".partial")
        with open(partial, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(columns)
            for row in ordered:
                writer.writerow(self._cells(row, columns))
        os.replace(partial, self.path)

    def _columns(self) -> list[str]:
        columns: list[str] = []
        for row in self.rows.values():
            columns += [c for c in row if c not in columns]
        return columns

    def _header(self) -> list[str]:
        with open(self.path, newline="") as f:
            return next(csv.reader(f), [])

    def _cells(self, row: dict, columns: list[str]) -> list[str]:
        return [_cell(c, row[c]) if c in row else "" for c in columns]
