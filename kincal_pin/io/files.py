"""Writing files safely: atomically, never over an input, never over an existing file unless
asked, never over something that is not a regular file.

A write goes to ``<name>.kincal-partial-<pid>.tmp`` beside the target and is renamed over
it when complete; the partial file is removed on every error path, and one left by a killed
run (its process gone) is removed by the next write to the same target.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Iterable, Mapping

from ..errors import KincalError


class FileExists(KincalError):
    def __init__(self, path):
        self.path = str(path)
        super().__init__(f"{path}: exists; pass overwrite=True (CLI: --overwrite) to replace it")


class UnsafeOutput(KincalError):
    """An output path that would destroy an input, another output or a special file."""


def _key(path) -> str:
    """A comparable identity of a path, existing or not (symbolic links followed)."""
    return os.path.normcase(os.path.realpath(os.fspath(path)))


def _same(a, b) -> bool:
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return _key(a) == _key(b)


def check_target(path, overwrite: bool = False, protect: Iterable = ()) -> Path:
    """Refuse a target that is an input (``protect``), that exists and is not a regular file,
    or that exists without ``overwrite``. Returns it as a Path."""
    path = Path(path)
    for p in protect:
        if p is not None and str(p) and _same(path, p):
            raise UnsafeOutput(f"{path}: is an input of this run; refusing to write over it "
                               "(choose another output name)")
    if path.is_dir():
        raise UnsafeOutput(f"{path}: is a folder; give a file name")
    if os.path.lexists(path):
        if not path.is_file():
            raise UnsafeOutput(f"{path}: exists and is not a regular file (device, socket, "
                               "pipe or broken link); refusing to replace it")
        if not overwrite:
            raise FileExists(path)
    if path.parent.exists() and not path.parent.is_dir():
        raise UnsafeOutput(f"{path}: its parent {path.parent} is not a folder")
    return path


def check_outputs(outputs: Mapping[str, object], inputs: Iterable = (), overwrite: bool = False) -> None:
    """Check every output of a command before any work is done.

    Args:
        outputs: {option name (for messages): path or None}.
        inputs: every file the command reads (robot description and includes, CSVs, JSON).
    Raises:
        UnsafeOutput / FileExists naming the option and the path.
    """
    inputs = [p for p in inputs if p is not None]
    given = [(k, v) for k, v in outputs.items() if v is not None]
    for i, (k, v) in enumerate(given):
        for k2, v2 in given[:i]:
            if _same(v, v2):
                raise UnsafeOutput(f"{v}: given as both {k2} and {k}; each output needs its own "
                                   "file")
        try:
            check_target(v, overwrite, inputs)
        except UnsafeOutput as exc:
            raise UnsafeOutput(f"{k} {exc}") from None


_PARTIAL = re.compile(r"\.kincal-partial-(\d+)\.tmp$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean_stale(path: Path) -> None:
    if not path.parent.is_dir():
        return
    for p in path.parent.glob(f"{path.name}.kincal-partial-*.tmp"):
        m = _PARTIAL.search(p.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            try:
                p.unlink()
            except OSError:
                pass


def atomic_write_bytes(path, data: bytes, overwrite: bool = False, protect: Iterable = ()) -> Path:
    """Write ``data`` to ``path`` through a partial file and a rename (see module docstring).

    Args:
        overwrite: replace an existing regular file (otherwise FileExists).
        protect: paths that must never be replaced, even with ``overwrite`` (the inputs).
    """
    path = check_target(path, overwrite, protect)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UnsafeOutput(f"{path}: cannot create its folder: {exc.strerror or exc}") from exc
    _clean_stale(path)
    tmp = path.with_name(f"{path.name}.kincal-partial-{os.getpid()}.tmp")
    umask = os.umask(0)
    os.umask(umask)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise UnsafeOutput(f"{path}: cannot write: {exc.strerror or exc}") from exc
    except BaseException:
        _unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str, overwrite: bool = False, protect: Iterable = ()) -> Path:
    """``atomic_write_bytes`` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite, protect)


def _unlink(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass
