"""Writing files safely: atomically, never over an input, never over an existing file unless
asked, never over something that is not a regular file, never through a planted link; and
reading inputs only when they are regular files.

A write goes to a fresh temporary file beside the target, created with ``tempfile.mkstemp``
(``O_CREAT | O_EXCL``: a name that exists, a symbolic link included, is never opened) as
``<name>.kincal-partial-<pid>-<random>.tmp``, and is renamed over the target when complete;
it is removed on every error path. One left by a killed run (its process gone) is removed by
the next write to the same target, if it is a regular file of ours (not a link).
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path

from ..errors import KincalError


class FileExists(KincalError):
    def __init__(self, path):
        self.path = str(path)
        super().__init__(f"{path}: exists; pass overwrite=True (CLI: --overwrite) to replace it")


class UnsafeOutput(KincalError):
    """An output path that would destroy an input, another output or a special file, or
    that cannot be written."""


class InputFileError(KincalError):
    """An input that is missing, unreadable or not a regular file (a pipe, a device, a
    folder): refused before anything is read from it.

    Attributes:
        path: the file as given.
        reason: the cause alone (``str(exc)`` is ``"[option ]{path}: {reason}"``).
    """

    def __init__(self, path, reason: str, option: str = ""):
        self.path, self.reason = str(path), reason
        super().__init__(f"{option} {path}: {reason}" if option else f"{path}: {reason}")


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _not_regular(path, mode: int, what: str) -> InputFileError:
    return InputFileError(path, f"is {_kind(mode)}, not a {what} (only regular files are read)")


def require_regular_file(path, what: str = "input") -> Path:
    """Refuse an input that is not an existing regular file (symbolic links followed), before
    anything opens it: a FIFO or a device such as ``/dev/zero`` would block or never end.

    Raises:
        InputFileError naming the path and the cause.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputFileError(path, f"cannot read: no such {what}") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise _not_regular(path, st.st_mode, what)
    return Path(path)


def read_input_bytes(path, what: str = "input", max_bytes: int | None = None,
                     limit_hint: str = "") -> bytes:
    """The content of an input that must be a regular file.

    Opened without blocking (``O_NONBLOCK``: a FIFO does not wait for a writer), then checked
    on the open descriptor (``fstat``), so that a file swapped for a pipe or a device after a
    check is refused too. ``max_bytes``: larger files are refused before reading
    (``limit_hint`` says how to lift the limit).

    Raises:
        InputFileError naming the path and the cause.
    """
    require_regular_file(path, what)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise _not_regular(path, st.st_mode, what)
        if max_bytes is not None and st.st_size > max_bytes:
            raise InputFileError(path, f"is {st.st_size / 1e6:.4g} MB, over the limit of "
                                 f"{max_bytes / 1e6:.4g} MB for a {what}{limit_hint}")
        try:
            data = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
        except OSError as exc:
            raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    if max_bytes is not None and len(data) > max_bytes:  # grew while read
        raise InputFileError(path, f"over the limit of {max_bytes / 1e6:.4g} MB for a {what}"
                             f"{limit_hint}")
    return data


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


def check_writable(path) -> None:
    """Refuse a target whose folder cannot be written: the folder, or the nearest existing
    one above it (missing folders are created by the write), must accept a new file, tried
    for real (a temporary file created and removed: ``os.access`` alone is wrong for root, on
    read-only mounts and under some access-control lists)."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    while not folder.exists():
        if folder.parent == folder:
            break
        folder = folder.parent
    if not folder.is_dir():
        raise UnsafeOutput(f"{path}: {folder} is not a folder")
    what = ("its folder" if folder == path.parent else
            f"{folder} (where its folder would be created)")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UnsafeOutput(f"{path}: cannot write in {what}: permission denied")
    try:  # named as the write's temporary file will be (a name too long fails here too)
        fd, probe = tempfile.mkstemp(prefix=_partial_prefix(path), suffix=".tmp", dir=folder)
    except OSError as exc:
        raise UnsafeOutput(f"{path}: cannot write in {what}: {exc.strerror or exc}") from None
    os.close(fd)
    _unlink(probe)


def check_outputs(outputs: Mapping[str, object], inputs: Iterable = (),
                  overwrite: bool = False) -> None:
    """Check every output of a command before any work is done: not an input, not another
    output, not a special file, not existing without ``overwrite``, in a writable folder.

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
            check_writable(v)
        except UnsafeOutput as exc:
            raise UnsafeOutput(f"{k} {exc}") from None


def _partial_prefix(path: Path) -> str:
    return f"{path.name}.kincal-partial-{os.getpid()}-"


_PARTIAL = re.compile(r"\.kincal-partial-(\d+)(?:-\w+)?\.tmp$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _clean_stale(path: Path) -> None:
    """Remove the partial files of killed runs writing ``path``: only names of our pattern,
    of a process that is gone, that are regular files owned by us (``lstat``: a link is
    never followed, nor removed)."""
    if not path.parent.is_dir():
        return
    try:
        names = os.listdir(path.parent)
    except OSError:
        return
    prefix = f"{path.name}.kincal-partial-"
    for name in names:
        if not name.startswith(prefix):
            continue
        m = _PARTIAL.search(name)
        if not m or name[:m.start()] != path.name:
            continue
        pid = int(m.group(1))
        if pid == os.getpid() or _alive(pid):
            continue
        p = path.parent / name
        try:
            st = os.lstat(p)
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode) and st.st_uid == os.getuid():
            _unlink(p)


def atomic_write_bytes(path, data: bytes, overwrite: bool = False, protect: Iterable = ()) -> Path:
    """Write ``data`` to ``path`` through a fresh temporary file and a rename (see the module
    docstring).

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
    umask = os.umask(0)
    os.umask(umask)
    tmp = None
    try:
        # O_CREAT | O_EXCL under a random name: never an existing file, never through a link
        fd, tmp = tempfile.mkstemp(prefix=_partial_prefix(path), suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~umask)  # as an ordinary new file (mkstemp: 0600)
            fh.write(data)
        if overwrite:
            os.replace(tmp, path)
        else:
            _publish_new(tmp, path)
    except FileExists:
        _unlink(tmp)
        raise
    except OSError as exc:
        _unlink(tmp)
        raise UnsafeOutput(f"{path}: cannot write: {exc.strerror or exc}") from exc
    except BaseException:
        _unlink(tmp)
        raise
    return path


def _publish_new(tmp: str, path: Path) -> None:
    """Give ``tmp`` the name ``path`` unless a file of that name appeared since the checks
    (a hard link fails on an existing name; where the file system has none, a rename after a
    last check)."""
    try:
        os.link(tmp, path, follow_symlinks=False)
    except FileExistsError:
        raise FileExists(path) from None
    except OSError:  # no hard links here (some network / FAT file systems)
        if os.path.lexists(path):
            raise FileExists(path) from None
        os.replace(tmp, path)
        return
    _unlink(tmp)


def atomic_write_text(path, text: str, overwrite: bool = False, protect: Iterable = ()) -> Path:
    """``atomic_write_bytes`` of UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite, protect)


def _unlink(p) -> None:
    if p is None:
        return
    try:
        os.unlink(p)
    except OSError:
        pass
