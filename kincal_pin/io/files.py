"""Writing files safely: atomically, and never over an existing file unless asked."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import KincalError


class FileExists(KincalError):
    def __init__(self, path):
        self.path = str(path)
        super().__init__(f"{path}: exists; pass overwrite=True (CLI: --overwrite) to replace it")


def atomic_write_text(path, text: str, overwrite: bool = False, protect=()) -> Path:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    Args:
        overwrite: replace an existing file (otherwise FileExists).
        protect: paths that must never be replaced, even with ``overwrite`` (the inputs).
    """
    path = Path(path)
    for p in protect:
        if p is not None and path.exists() and Path(p).exists() and path.resolve() == Path(p).resolve():
            raise KincalError(f"{path}: refusing to overwrite the input file")
    if path.exists() and not overwrite:
        raise FileExists(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file ordinary permissions
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
