"""Export file names and the results one export may hold: checked before anything is written."""

from __future__ import annotations

from pathlib import Path

from fieldsdk.core.errors import InputError

#: default file suffix per format
SUFFIX = {"parquet": ".parquet", "csv": ".csv", "kloppy": ".parquet", "fifa-submission": ".npz",
          "rerun": ".rrd"}
#: the file suffixes each format writes (the first is the default, :data:`SUFFIX`)
SUFFIXES = {"parquet": (".parquet",), "csv": (".csv",), "kloppy": (".parquet", ".csv"),
            "fifa-submission": (".npz",), "rerun": (".rrd",)}


def check_suffix(path: str | Path, format: str) -> None:
    """Refuse an output name whose suffix is not one ``format`` writes (:data:`SUFFIXES`)."""
    path = Path(path)
    allowed = SUFFIXES[format]
    if path.suffix.lower() not in allowed:
        names = " or ".join(allowed)
        raise InputError(f"the {format} export writes a {names} file; expected a name ending in {names}, "
                         f"got '{path.suffix}'" if path.suffix else f"the {format} export writes a {names} "
                         f"file; expected a name ending in {names}", file=str(path))


def check_unique_sequences(results: list, format: str) -> None:
    """Refuse results that share a sequence name: the exports tell clips apart by it."""
    seen: set[str] = set()
    for r in results:
        if r.sequence in seen:
            raise InputError(f"two results share a sequence name ('{r.sequence}'); the {format} export tells "
                             "clips apart by it: give each clip's result once")
        seen.add(r.sequence)
