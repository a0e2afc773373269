"""The options of a calibration, made once and never changed (frozen dataclasses).

``CalibrationOptions``: what the user chose (``calibrate``'s keywords, checked), read by
every stage of the pipeline (``calibrate.py``). ``FitOptions``: the bundle every fit of the
job shares (robot, measurements, weights, reference frames, known frames, loss, prior,
residual kind), passed from ``calibrate`` to the model choice (``selection``) and on to
each ``fit``; a variant (other poses, other weights, other frames) is a copy with those
fields replaced (``but``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import pinocchio as pin

from .diagnostics import PLAUSIBLE
from .errors import InvalidArgument, ModelError
from .measurements.dataset import Measurements
from .parameters import models
from .parameters.subset import ParameterSubset, is_pattern_list
from .problem import Sigmas
from .robot import Robot

_EMPTY: Mapping = MappingProxyType({})


def _frozen(mapping) -> Mapping:
    """A read-only copy of ``mapping`` (one made here is kept: copies share it)."""
    if isinstance(mapping, MappingProxyType):
        return mapping
    return _EMPTY if not mapping else MappingProxyType(dict(mapping))


def known_frames(known_base, known_markers) -> frozenset:
    """Names of the frames given as known ("base", "marker<k>")."""
    return frozenset(({"base"} if known_base is not None else set())
                     | {f"marker{k}" for k in (known_markers or {})})


@dataclass(frozen=True)
class FitOptions:
    """What one fit reads besides the model: see ``fit.fit`` for each field.

    ``base``/``markers``: reference frames (None: closed-form estimates); ``known``: the
    frames among them that are fixed; ``prior``: the widths (length [m], angle [rad]) of a
    model with ``prior_widths`` (None: ``models.PRIOR``); ``residual``: "pose" or "ik";
    ``subset``: the geometric parameters estimated (``ParameterSubset``; None: all)."""

    robot: Robot
    measurements: Measurements
    sigmas: Sigmas
    base: pin.SE3 | None = None
    markers: Mapping | None = None
    known: frozenset = frozenset()
    loss: str = "linear"
    prior: tuple | None = None
    residual: str = "pose"
    subset: ParameterSubset | None = None

    def __post_init__(self):
        if self.markers is not None:
            object.__setattr__(self, "markers", _frozen(self.markers))
        object.__setattr__(self, "known", frozenset(self.known))

    @property
    def robust(self) -> bool:
        return self.loss != "linear"

    def but(self, **changes) -> FitOptions:
        """A copy with ``changes`` (other poses, weights, frames ...)."""
        return dataclasses.replace(self, **changes)

    def fit_args(self, kind: str) -> dict:
        """``fit.fit``'s arguments for the model ``kind``:
        ``fit(**o.fit_args(kind), start=...)``."""
        return {"robot": self.robot, "meas": self.measurements, "kind": kind,
                "sigmas": self.sigmas, "base": self.base,
                "markers": None if self.markers is None else dict(self.markers),
                "loss": self.loss, "prior": self.prior, "known": self.known,
                "residual": self.residual, "subset": self.subset}


@dataclass(frozen=True)
class CalibrationOptions:
    """``calibrate``'s choices, checked (see ``calibrate`` for each). ``sigmas``: the
    user's noise (fixed weights), or None (estimated from the residuals)."""

    params: str = "auto"
    sigmas: Sigmas | None = None
    loss: str = "linear"
    folds: int | None = None
    base: pin.SE3 | None = None
    markers: Mapping = field(default_factory=lambda: _EMPTY)
    verbose: bool = False
    plausible: tuple = PLAUSIBLE
    prior: tuple | None = None
    known_base: pin.SE3 | None = None
    known_markers: Mapping = field(default_factory=lambda: _EMPTY)
    cv_order: str = "auto"
    residual: str = "auto"
    solver: str = "lm"
    solver_options: Mapping = field(default_factory=lambda: _EMPTY)
    rule: str = "1%"
    #: globs of the geometric parameters estimated / held at nominal (ablations)
    only: tuple = ()
    exclude: tuple = ()

    def __post_init__(self):
        from .solvers.global_opt import SOLVERS
        for name in ("markers", "known_markers", "solver_options"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "sigmas", Sigmas.given(self.sigmas))
        if self.solver not in SOLVERS:
            raise InvalidArgument(f"unknown solver {self.solver!r}; choose one of "
                                  f"{', '.join(SOLVERS)}")
        if self.prior is not None:
            from .problem import check_prior
            object.__setattr__(self, "prior", check_prior(self.prior))
        if self.residual == "ik" and self.params == "auto":
            raise ModelError("residual='ik' fits one model: choose params frames, offsets or "
                             "physical (the model choice of params='auto' is in pose space)")
        if self.params != "auto" and self.params not in models.MODELS \
                and not is_pattern_list(self.params):
            raise ModelError(f"unknown params {self.params!r}; choose auto or one of "
                             + ", ".join(models.names()) + "; or parameter names / globs "
                             "separated by commas (e.g. 'joint2.tx,joint3.*')")
        object.__setattr__(self, "only", ParameterSubset(self.only).only)
        object.__setattr__(self, "exclude", ParameterSubset(exclude=self.exclude).exclude)
        if self.subset and self.params == "auto":
            raise ModelError("a parameter subset (only / exclude) is of one model: choose "
                             "params (e.g. full), not auto")

    @property
    def subset(self) -> ParameterSubset | None:
        """The estimated geometric parameters (None: every one of the model)."""
        s = ParameterSubset(self.only, self.exclude)
        return s if s else None

    @property
    def user_sigmas(self) -> bool:
        return self.sigmas is not None

    @property
    def known(self) -> frozenset:
        return known_frames(self.known_base, self.known_markers)

    @property
    def start_base(self) -> pin.SE3 | None:
        """The sensor-to-base placement to start from: the known one, else the given one."""
        return self.known_base if self.known_base is not None else self.base

    @property
    def start_markers(self) -> dict:
        """The marker placements to start from: the given ones, the known ones over them."""
        return {**self.markers, **self.known_markers}

    @property
    def unrefined(self) -> bool:
        """A global optimizer's own answer, without LM refinement."""
        from .solvers.global_opt import GLOBAL_SOLVERS
        return self.solver in GLOBAL_SOLVERS and not self.solver_options.get("refine", True)


__all__ = ["CalibrationOptions", "FitOptions", "known_frames"]
