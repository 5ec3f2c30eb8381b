"""Write files atomically: a temporary sibling is renamed into place only on success.

A process killed at any point (even ``kill -9``) leaves either the old file or the new one
under the final name, never a part; at worst a hidden ``.NAME.*.part`` sibling remains (and,
for a streamed result, a hidden ``.NAME.*.parts`` directory of its arrays so far), which the
next run writing ``NAME`` removes (:func:`remove_leftovers`).

Testing hook: with ``FIELDSDK_TEST_KILL_AT=NAME`` (or ``NAME#K``) in the environment the
process kills itself with SIGKILL just before renaming the (complete) temporary into a file
called ``NAME`` (the K-th time), so fault tests can stop a command at an exact point.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import signal
import tempfile
from pathlib import Path
from typing import Iterator


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)   # elsewhere: set and restore at once
    os.umask(mask)
    return mask


def _default_mode() -> int:
    """``0o666`` less the process umask: what ``open(path, "w")`` would have given the file."""
    return 0o666 & ~_umask()


#: the testing hook's environment variable (see the module docstring)
KILL_ENV = "FIELDSDK_TEST_KILL_AT"
_kill_counts: dict[str, int] = {}


def _kill_point(target: Path) -> None:
    """SIGKILL this process if ``FIELDSDK_TEST_KILL_AT`` names ``target`` (testing hook)."""
    spec = os.environ.get(KILL_ENV)
    if not spec:
        return
    name, _, nth = spec.partition("#")
    if name != target.name:
        return
    _kill_counts[name] = _kill_counts.get(name, 0) + 1
    if _kill_counts[name] >= int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


def _temp_beside(target: Path) -> str:
    """A new hidden temporary file beside ``target``. A failure to make it (a missing or read-only
    directory) is raised naming ``target``, the file the user asked for, not the temporary."""
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    except OSError as exc:
        if exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(target)) from exc
    os.close(fd)
    return tmp


def remove_leftovers(target: str | os.PathLike) -> int:
    """Remove the hidden temporaries an interrupted writer of ``target`` left beside it (``.NAME.*.part``
    files, ``.NAME.*.parts`` directories of a streamed result); returns how many. Called by a job about
    to write ``target`` itself, so nothing of another output is touched."""
    target = Path(target)
    if not target.parent.is_dir():
        return 0
    n = 0
    for p in target.parent.glob(f".{glob.escape(target.name)}.*"):
        if p.name.endswith(".part") and p.is_file():
            p.unlink(missing_ok=True)
        elif p.name.endswith(".parts") and p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            continue
        n += 1
    return n


def user_path(failed: str | os.PathLike | None, targets: "list[str | os.PathLike]") -> str | None:
    """The output a user asked for behind an error's file name: the target whose hidden temporary file
    (:func:`_temp_beside`) ``failed`` is, else ``failed`` itself (else the first target)."""
    if failed is None:
        return str(targets[0]) if targets else None
    f = Path(failed)
    for t in map(Path, targets):
        if f == t or (f.parent == t.parent and f.name.startswith(f".{t.name}.")):
            return str(t)
    return str(f)


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[str]:
    """Yield a temporary path beside ``target``; on normal exit it replaces ``target``.

    On any exception the temporary file is removed and ``target`` is left untouched, so a
    failed run never leaves a half-written output. A system error without a file name (a
    full disk while writing) is raised again naming ``target``.
    """
    target = Path(target)
    tmp = _temp_beside(target)
    try:
        yield tmp
        # mkstemp makes 0600, and some writers (safetensors) recreate the file so: set the
        # ordinary mode once the writer is done
        os.chmod(tmp, _default_mode())
        _kill_point(target)
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename in (None, tmp) and exc.errno is not None:
            raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(target)) from exc
        raise


@contextlib.contextmanager
def atomic_paths(targets: "list[str | os.PathLike]") -> Iterator[list[str]]:
    """Like :func:`atomic_path` for several files: all of them appear only if every write succeeds.

    Temporary siblings are renamed into place one after another once the block has finished
    without error; on any exception every temporary file is removed and no target is touched.
    """
    paths = [Path(t) for t in targets]
    if len(set(p.resolve() for p in paths)) != len(paths):
        raise ValueError(f"duplicate output paths in {[str(p) for p in paths]}")
    tmps: list[str] = []
    try:
        for p in paths:
            tmps.append(_temp_beside(p))
        yield list(tmps)
        for tmp, p in zip(tmps, paths):
            os.chmod(tmp, _default_mode())
            _kill_point(p)
            os.replace(tmp, p)
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
