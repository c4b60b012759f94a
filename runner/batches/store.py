"""A batch's results folder: Parquet parts written atomically, and the manifest.

Layout of ``DIR``::

    manifest.json                 the sweep, software and SUMO versions, sessions
    results/part-SSS-NNNNNN.parquet
    trajectories/<engine>/part-SSS-NNNNNN.parquet   (keep = "trajectories")

Each part is written to a hidden temporary file (``.part-….tmp``) in the same
folder, flushed to disk and renamed into place with :func:`os.replace`, so a
part either exists complete or not at all; readers only ever open
``part-*.parquet``. A results part is renamed after the trajectory parts of
its runs, so a run's row implies its trajectory is stored. Trajectory parts
whose results part never appeared (a killed batch) are removed on resume.

The results table has one row per run (docs/design.md §4.4): ``key``, ``case_key``,
``run_index``, ``engine``, one column per swept input, the outcome
(``collision``, ``ttc``, ``min_gap``, ``t_min_gap``; null for a failed run),
``status`` (``ok``/``failed``), ``error``, ``wall_time_s``,
``software_version`` and ``sumo_version`` (null for analytic runs).
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = [
    "MANIFEST_NAME",
    "OUTCOME_COLUMNS",
    "results_schema",
    "ResultsFolder",
    "CorruptResultsError",
    "read_results",
    "read_manifest",
]

logger = logging.getLogger(__name__)

MANIFEST_NAME = "manifest.json"
_RESULTS = "results"
_TRAJECTORIES = "trajectories"
_PART = re.compile(r"^part-(\d{3,})-(\d{6,})\.parquet$")

#: Output columns of a run and their Arrow types.
OUTCOME_COLUMNS: dict[str, pa.DataType] = {
    "collision": pa.bool_(),
    "ttc": pa.float64(),
    "min_gap": pa.float64(),
    "t_min_gap": pa.float64(),
    "status": pa.string(),
    "error": pa.string(),
    "wall_time_s": pa.float64(),
    "software_version": pa.string(),
    "sumo_version": pa.string(),
}
_LEADING = {
    "key": pa.string(),
    "case_key": pa.string(),
    "run_index": pa.int64(),
    "engine": pa.string(),
}
_KIND_TYPES = {"float": pa.float64(), "string": pa.string(), "text": pa.string(), "bool": pa.bool_()}


def results_schema(input_kinds: Sequence[tuple[str, str]]) -> pa.Schema:
    """The Arrow schema of a batch's results table.

    Parameters
    ----------
    input_kinds : sequence of (str, str)
        ``(column, kind)`` for each swept input; kind is ``"float"``,
        ``"string"``, ``"text"``, ``"bool"`` or ``"int"``.
    """
    fields = [pa.field(name, t) for name, t in _LEADING.items()]
    for name, kind in input_kinds:
        fields.append(pa.field(name, pa.int64() if kind == "int" else _KIND_TYPES[kind]))
    fields += [pa.field(name, t) for name, t in OUTCOME_COLUMNS.items()]
    return pa.schema(fields)


class CorruptResultsError(ValueError):
    """A file of a results folder cannot be read (a manifest that is no JSON object, a damaged part)."""


def _read_part(path: Path, columns: list[str] | None = None, remedy: str = "") -> pa.Table:
    """One Parquet part; a damaged one raises :class:`CorruptResultsError` naming it and ``remedy``."""
    try:
        return pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as exc:
        raise CorruptResultsError(f"{path} is damaged ({exc}){remedy}") from None


def _write_atomically(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        pq.write_table(table, handle, compression="zstd")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def _write_json_atomically(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", encoding="utf-8") as handle:
        json.dump(obj, handle, indent=2, sort_keys=False)
        handle.write("\n")
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def _parts(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if _PART.match(p.name))


class ResultsFolder:
    """Reads and writes one batch's results folder.

    Parameters
    ----------
    root : Path
        The folder (``--out DIR``).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        """``DIR/manifest.json``."""
        return self.root / MANIFEST_NAME

    @property
    def results_dir(self) -> Path:
        """``DIR/results``."""
        return self.root / _RESULTS

    def exists(self) -> bool:
        """Whether the folder holds a batch (has a manifest)."""
        return self.manifest_path.is_file()

    def read_manifest(self) -> dict[str, Any]:
        """The manifest as a dict.

        Raises
        ------
        CorruptResultsError
            It is not a JSON object.
        """
        try:
            manifest = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CorruptResultsError(f"{self.manifest_path} is not valid JSON ({exc})") from None
        if not isinstance(manifest, dict):
            raise CorruptResultsError(f"{self.manifest_path} is not a JSON object")
        return manifest

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        """Write the manifest atomically."""
        self.root.mkdir(parents=True, exist_ok=True)
        _write_json_atomically(manifest, self.manifest_path)

    def result_parts(self) -> list[Path]:
        """The complete results parts, in name order."""
        return _parts(self.results_dir)

    def finished_keys(self) -> set[str]:
        """Keys of every run with a row (ok or failed)."""
        keys: set[str] = set()
        for part in self.result_parts():
            keys.update(self._read_result_part(part, columns=["key"]).column("key").to_pylist())
        return keys

    def _read_result_part(self, part: Path, columns: list[str] | None = None) -> pa.Table:
        # Runs are finished when their key is in a results part: without the part, --resume redoes them
        # (and clean() removes the trajectory parts of the same name).
        remedy = f"; delete it to redo its runs with: cutin-acc batch SPEC --out {self.root} --resume"
        return _read_part(part, columns, remedy)

    def clean(self) -> int:
        """Remove leftover temporary files and orphaned trajectory parts; return how many."""
        removed = 0
        done = {p.name for p in self.result_parts()}
        folders = [self.results_dir]
        traj_root = self.root / _TRAJECTORIES
        if traj_root.is_dir():
            folders += [p for p in traj_root.iterdir() if p.is_dir()]
        for folder in folders:
            if not folder.is_dir():
                continue
            for path in folder.iterdir():
                orphan = folder != self.results_dir and _PART.match(path.name) and path.name not in done
                if (path.name.startswith(".") and path.name.endswith(".tmp")) or orphan:
                    path.unlink()
                    removed += 1
        if removed:
            logger.info("removed %d temporary or orphaned file(s) in %s", removed, self.root)
        return removed

    def write_part(
        self,
        name: str,
        rows: list[dict[str, Any]],
        schema: pa.Schema,
        trajectories: dict[str, list[pd.DataFrame]] | None = None,
    ) -> None:
        """Write one results part (and its trajectory parts first), each atomically.

        Parameters
        ----------
        name : str
            ``part-SSS-NNNNNN.parquet``.
        rows : list of dict
            Results rows (keys of ``schema``).
        schema : pyarrow.Schema
        trajectories : dict, optional
            Engine name to trajectory tables (each with a ``key`` column).
        """
        if not _PART.match(name):
            raise ValueError(f"part name must look like part-000-000000.parquet, got {name!r}")
        for engine, frames in (trajectories or {}).items():
            if not frames:
                continue
            folder = self.root / _TRAJECTORIES / engine
            folder.mkdir(parents=True, exist_ok=True)
            table = pa.Table.from_pandas(pd.concat(frames, ignore_index=True), preserve_index=False)
            _write_atomically(table, folder / name)
        self.results_dir.mkdir(parents=True, exist_ok=True)
        _write_atomically(pa.Table.from_pylist(rows, schema=schema), self.results_dir / name)

    def read(self) -> pd.DataFrame:
        """The results table, one row per run, sorted by ``run_index``."""
        parts = self.result_parts()
        if not parts:
            raise FileNotFoundError(f"{self.root} holds no results (no results/part-*.parquet)")
        table = pa.concat_tables([self._read_result_part(p) for p in parts])
        return table.to_pandas().sort_values("run_index", kind="stable").reset_index(drop=True)

    def read_trajectories(self, engine: str) -> pd.DataFrame:
        """The stored trajectories of ``engine`` (``keep = "trajectories"``), one row per sample."""
        parts = _parts(self.root / _TRAJECTORIES / engine)
        if not parts:
            raise FileNotFoundError(f"{self.root} holds no {engine} trajectories")
        return pa.concat_tables([_read_part(p) for p in parts]).to_pandas()


def read_results(root: str | Path) -> pd.DataFrame:
    """The results table of the batch in ``root`` (see :meth:`ResultsFolder.read`)."""
    return ResultsFolder(root).read()


def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest of the batch in ``root``."""
    folder = ResultsFolder(root)
    if not folder.exists():
        raise FileNotFoundError(f"{root} is not a batch results folder (no {MANIFEST_NAME})")
    return folder.read_manifest()
