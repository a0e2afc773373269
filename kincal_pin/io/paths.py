"""Where a robot description may read files from: its own folders, nothing else.

A description is untrusted input. The files it names (xacro includes, YAML it loads, meshes
drawn or embedded in a page) are read only when they resolve, symbolic links followed, inside
one of the robot's *roots*:

- the folder of the description file, and the ROS package it lies in (the nearest folder
  above it holding a ``package.xml``), if any;
- the package folders the caller gave (``package_dirs``, ``--package-dir``).

``package://pkg/rest`` resolves to a package named ``pkg`` among those roots (a root named
``pkg``, a folder ``pkg`` inside one, or a package root above the file) and must stay inside
that package; ``file://`` and plain paths must lie inside a root. Anything else is refused,
with the reason, and never opened.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


def _real(p: Path) -> Path:
    return Path(os.path.realpath(p))


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def package_root(folder: Path) -> Path | None:
    """The nearest folder at or above ``folder`` holding a ``package.xml``."""
    for d in (folder, *folder.parents):
        if (d / "package.xml").is_file():
            return d
    return None


@dataclass
class ResourceRoots:
    """The folders a robot's description may read from (see the module docstring).

    Attributes:
        base: folder of the description file (relative paths start here), or None.
        roots: resolved folders inside which reading is allowed.
    """

    base: Path | None = None
    roots: list[Path] = field(default_factory=list)

    @classmethod
    def for_file(cls, path: Path | None, package_dirs: Sequence[os.PathLike] = ()) -> ResourceRoots:
        roots: list[Path] = []
        base = None
        if path is not None:
            base = _real(Path(path).parent)
            roots.append(base)
            pkg = package_root(base)
            if pkg is not None:
                roots.append(pkg)
        roots += [_real(Path(d)) for d in package_dirs]
        uniq: list[Path] = []
        for r in roots:
            if r not in uniq:
                uniq.append(r)
        return cls(base, uniq)

    def allows(self, path: os.PathLike) -> bool:
        p = _real(Path(path))
        return any(_inside(p, r) for r in self.roots)

    def find_package(self, pkg: str) -> Path | None:
        """Folder of package ``pkg``: a root named ``pkg``, a folder ``pkg`` in a root, or a
        ROS package (``package.xml``) named ``pkg`` above a root."""
        for r in self.roots:
            if r.name == pkg and r.is_dir():
                return r
            if (r / pkg).is_dir():
                return _real(r / pkg)
        for r in self.roots:
            for d in r.parents:
                if d.name == pkg and (d / "package.xml").is_file():
                    return d
        return None

    def resolve(self, uri: str, base: Path | None = None) -> tuple[Path | None, str]:
        """(path, "") for a resource the description may read, or (None, reason)."""
        base = self.base if base is None else base
        if uri.startswith("package://"):
            pkg, _, rest = uri[len("package://"):].partition("/")
            root = self.find_package(pkg)
            if root is None:
                return None, f"package {pkg!r} not found among {self.describe()}"
            p = _real(root / rest)
            if not _inside(p, root):
                return None, f"{uri!r} leaves its package folder {root}"
            return p, ""
        if uri.startswith("file://"):
            p = Path(uri[len("file://"):])
        else:
            p = Path(uri)
            if not p.is_absolute():
                if base is None:
                    return None, f"relative path {uri!r} without a file to start from"
                p = base / p
        p = _real(p)
        if not self.allows(p):
            return None, f"{uri!r} is outside the robot's folders ({self.describe()})"
        return p, ""

    def describe(self) -> str:
        return ", ".join(str(r) for r in self.roots) or "no folder"
