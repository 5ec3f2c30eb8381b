"""Exports of results to the tools analysts use: pandas/Parquet/CSV, kloppy, the FIFA
challenge submission, rerun.

::

    df = result.to_dataframe()                       # tidy long table (pandas)
    ds = result.to_kloppy()                          # kloppy TrackingDataset
    export([result], "poses.parquet", "parquet")    # or csv, kloppy, fifa-submission, rerun

pandas, pyarrow and kloppy come with the ``export`` extra, rerun-sdk with ``rerun``; a
missing one raises :class:`MissingDependencyError` saying what to install.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

from fieldsdk.core.errors import InputError
from fieldsdk.io.atomic import atomic_path
from fieldsdk.io.outputs import write_fifa_submission
from fieldsdk.export._optional import MissingDependencyError, require
from fieldsdk.export.names import SUFFIX, SUFFIXES, check_suffix, check_unique_sequences
from fieldsdk.export.kloppy import fieldsdk_coordinate_system, kloppy_positions, to_kloppy
from fieldsdk.export.rerun import write_rerun
from fieldsdk.export.table import COLUMNS, player_names, to_columns, to_dataframe, write_table

if TYPE_CHECKING:
    from fieldsdk.result import Result

#: ``fieldsdk export --format`` choices.
FORMATS = ("parquet", "csv", "kloppy", "fifa-submission", "rerun")
def write_kloppy(results: "Result | Iterable[Result]", path: str | Path, *,
                 coordinate_system: Any = None, teams: dict[str, str] | None = None) -> Path:
    """Write kloppy's own tracking table (``TrackingDataset.to_df()``: ``frame_id``, ``timestamp``,
    ``<player>_x``, ``<player>_y``, ...) to ``.parquet`` or ``.csv``, one ``sequence`` column apart.

    ``timestamp`` is in seconds (a float, not a timedelta's text), the player columns follow
    the result's track order with one dtype each (positions, ``_z``, ``_d``, ``_s`` float64;
    ``_track`` a nullable integer, empty where the player is absent).

    ``coordinate_system`` is any kloppy coordinate system or provider name (default fieldsdk's
    frame: centre origin, metres, y away from the main camera).
    """
    pd = require("pandas", "the kloppy export")
    path = Path(path)
    check_suffix(path, "kloppy")
    results = [results] if hasattr(results, "joints_world") else list(results)
    check_unique_sequences(results, "kloppy")
    parts = []
    for r in results:
        df = to_kloppy(r, teams=teams, coordinate_system=coordinate_system).to_df(engine="pandas")
        df = tidy_kloppy_table(df, player_names(r), pd)
        df.insert(0, "sequence", r.sequence)
        parts.append(df)
    df = pd.concat(parts, ignore_index=True)
    csv = path.suffix.lower() == ".csv"
    if not csv:
        require("pyarrow", "the kloppy export to Parquet")
        df = typed_empty_columns(df)                # no ball, no speeds: give all-None columns a type
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False) if csv else df.to_parquet(tmp, index=False)
    return path


#: kloppy columns that hold numbers (also when a dataset leaves them all empty)
NUMERIC_SUFFIXES = ("_x", "_y", "_z", "_d", "_s", "_speed")


def typed_empty_columns(df):
    """``df`` with each all-empty column typed for Parquet (which has no type for a column of
    ``None``): float64 NaN for kloppy's numeric columns, nullable strings for the rest — the Parquet
    file keeps every column its CSV has."""
    df = df.copy()
    for c in df.columns[df.isna().all()]:
        df[c] = df[c].astype("float64" if str(c).endswith(NUMERIC_SUFFIXES) else "string")
    return df


def tidy_kloppy_table(df, ids: list[str], pd):
    """kloppy's ``to_df()`` table with ``timestamp`` in seconds, the player columns in track
    order and one dtype per column (float64, ``Int64`` for ``_track``)."""
    df = df.copy()
    if "timestamp" in df and pd.api.types.is_timedelta64_dtype(df["timestamp"]):
        df["timestamp"] = df["timestamp"].dt.total_seconds()
    player_cols = [c for pid in ids for c in df.columns if c.rsplit("_", 1)[0] == str(pid)
                   and c.rsplit("_", 1)[-1] in ("x", "y", "z", "d", "s", "track")]
    for c in player_cols:
        kind = c.rsplit("_", 1)[-1]
        df[c] = pd.to_numeric(df[c], errors="coerce")
        df[c] = df[c].astype("Int64") if kind == "track" else df[c].astype("float64")
    rest = [c for c in df.columns if c not in set(player_cols)]
    return df[rest + player_cols]


def _target(path: str | Path, format: str, results: list) -> Path:
    """``path`` as given when it names a file; a directory (one that exists, or a name ending in ``/``,
    as ``fieldsdk run`` reads it) gets a default file name, a bare name a suffix."""
    suffix = SUFFIX[format]
    trailing = isinstance(path, str) and path.endswith(("/", os.sep))
    path = Path(path)
    if trailing and path.exists() and not path.is_dir():
        raise InputError("exists and is not a directory (the name ends in '/')", file=str(path))
    if trailing or path.is_dir() or (format == "rerun" and len(results) > 1):
        if format == "rerun":
            return path
        name = "submission" if format == "fifa-submission" else (
            results[0].sequence if len(results) == 1 else "results")
        return path / f"{name}{suffix}"
    return path if path.suffix else path.with_suffix(suffix)


def export(results: "Result | Iterable[Result]", path: str | Path, format: str, **options: Any) -> list[Path]:
    """Write ``results`` in ``format`` (one of :data:`FORMATS`) to ``path``; returns the files written.

    Tables, kloppy and the submission hold every result in one file; ``rerun`` writes one
    ``.rrd`` per result (``path`` is a directory when there are several). A ``path`` without
    a suffix gets the format's (:data:`SUFFIX`); a directory (one that exists, or a name ending
    in ``/``) gets a file named after the sequence (``submission.npz`` for the submission).
    Options: ``include_absent`` (tables), ``coordinate_system``, ``teams`` (kloppy).
    """
    results = [results] if hasattr(results, "joints_world") else list(results)
    if not results:
        raise InputError("nothing to export: no results")
    if format not in FORMATS:
        raise InputError(f"unknown export format '{format}'; expected one of {', '.join(FORMATS)}")
    known = {"parquet": {"include_absent"}, "csv": {"include_absent"}, "kloppy": {"coordinate_system", "teams"},
             "fifa-submission": set(), "rerun": {"pitch"}}[format]
    extra = sorted(k for k, v in options.items() if v is not None and k not in known)
    if extra:
        raise InputError(f"option(s) {', '.join(extra)} do not apply to the {format} export")
    options = {k: v for k, v in options.items() if k in known and v is not None}
    check_unique_sequences(results, format)
    path = _target(path, format, results)
    if not (format == "rerun" and len(results) > 1):
        check_suffix(path, format)
    if format in ("parquet", "csv"):
        return [write_table(results, path, format, **options)]
    if format == "kloppy":
        return [write_kloppy(results, path, **options)]
    if format == "fifa-submission":
        return [write_fifa_submission(results, path)]
    if len(results) == 1 and path.suffix:
        return [write_rerun(results[0], path, **options)]
    if path.suffix:
        raise InputError(f"{len(results)} results make {len(results)} .rrd files: expected a directory",
                         file=str(path))
    return [write_rerun(r, path / f"{r.sequence}.rrd", **options) for r in results]


__all__ = ["FORMATS", "SUFFIX", "SUFFIXES", "check_suffix", "check_unique_sequences", "COLUMNS", "export", "to_columns", "to_dataframe", "write_table", "to_kloppy",
           "kloppy_positions", "fieldsdk_coordinate_system", "write_kloppy", "write_rerun",
           "MissingDependencyError", "require"]
