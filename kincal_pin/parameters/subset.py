"""A subset of a model's geometric parameters, by name or glob, for ablations: the parameters
outside it are held at nominal (zero error), neither estimated nor counted.

``ParameterSubset(only=("joint[1-3].*",), exclude=("*.rz",))``: of the model's names, those
matching an ``only`` pattern (all when none is given) and no ``exclude`` pattern are
estimated. Patterns are shell globs (``fnmatch``, case-sensitive: ``*``, ``?``, ``[1-3]``).
A pattern that matches no parameter of the model is an error listing the model's names: a
typo never silently estimates everything.

``model_for(robot, meas, patterns)``: the simplest registered model whose parameter names
every pattern matches (``params="joint2.tx,joint3.*"``: the model follows from the names).
The frames (sensor-to-base, markers) are not in a subset: fix them with ``known_base`` /
``known_markers``.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from . import models

#: characters that make a ``params=`` value a list of names or globs instead of a model name
PATTERN_CHARS = frozenset(",*?[.")


def split_patterns(text) -> tuple[str, ...]:
    """``"a, b*"`` or a sequence of strings -> ("a", "b*"); empty items dropped."""
    if text is None:
        return ()
    items = text.split(",") if isinstance(text, str) else list(text)
    return tuple(s.strip() for s in items if str(s).strip())


def is_pattern_list(params: str) -> bool:
    """Whether a ``params=`` value names parameters (a list of names or globs), not a model."""
    return isinstance(params, str) and params not in models.MODELS and params != "auto" \
        and bool(PATTERN_CHARS & set(params))


def _available(names: list[str], limit: int = 80) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


@dataclass(frozen=True)
class ParameterSubset:
    """Which geometric parameters of a model are estimated (see the module docstring).

    Attributes:
        only: globs of the estimated parameters (empty: every parameter).
        exclude: globs of parameters held at nominal even when ``only`` matches them.
    """

    only: tuple = ()
    exclude: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "only", split_patterns(self.only))
        object.__setattr__(self, "exclude", split_patterns(self.exclude))

    def __bool__(self) -> bool:
        return bool(self.only or self.exclude)

    def describe(self) -> str:
        parts = ([f"only {', '.join(self.only)}"] if self.only else []) + \
                ([f"excluding {', '.join(self.exclude)}"] if self.exclude else [])
        return "; ".join(parts)

    def held(self, names: list[str], model: str = "") -> np.ndarray:
        """(len(names),) True for the parameters held at nominal. ModelError when a pattern
        matches none of ``names`` (the message lists them) or nothing is left to estimate."""
        names = list(names)
        of = f" of the {model!r} model" if model else ""
        for option, patterns in (("only", self.only), ("exclude", self.exclude)):
            for pat in patterns:
                if not fnmatch.filter(names, pat):
                    raise ModelError(f"parameter subset: {option} {pat!r} matches no "
                                     f"parameter{of}; available: {_available(names)}")
        keep = np.array([(not self.only or any(fnmatch.fnmatchcase(n, p) for p in self.only))
                         and not any(fnmatch.fnmatchcase(n, p) for p in self.exclude)
                         for n in names], bool)
        if names and not keep.any():
            raise ModelError(f"parameter subset ({self.describe()}): no parameter{of} is left "
                             f"to estimate; available: {_available(names)}")
        return ~keep


def model_for(robot, meas, patterns) -> str:
    """The simplest geometric model of the registry (its simplicity order) that the robot
    supports and in whose parameter names every pattern matches; ModelError listing the
    names of the models tried otherwise."""
    patterns = split_patterns(patterns)
    tried = {}
    for name in models.names(geometric=True):
        try:
            blocks = models.get(name).blocks(robot, meas)
        except ModelError:
            continue
        names = [p.name for b in blocks for p in b.parameters]
        if names and all(fnmatch.filter(names, pat) for pat in patterns):
            return name
        tried[name] = names
    if not tried:
        raise ModelError("parameter subset: no geometric model applies to this robot")
    first = next(iter(tried))
    missing = [p for p in patterns if not fnmatch.filter(tried[first], p)]
    raise ModelError(f"params {', '.join(patterns)!r}: no model has parameters matching "
                     f"{', '.join(repr(m) for m in missing)} (tried {', '.join(tried)}); "
                     f"available in {first!r}: {_available(tried[first])}")


__all__ = ["ParameterSubset", "is_pattern_list", "model_for", "split_patterns"]
