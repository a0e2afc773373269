"""The kinematics protocol: what the rest of the package asks of a robot's kinematics.

``Robot.kinematics`` is built once by the loader: ``SerialKinematics`` (a tree: Pinocchio's
forward kinematics and frame kinematic regressor) or ``ClosedLoopKinematics`` (loops closed
per pose, parameter Jacobians by the implicit function theorem). Callers ask the protocol;
none of them asks whether a robot has loops.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


def link_placements(model, qs: np.ndarray, frames) -> tuple[dict, dict]:
    """({fid: R (N, 3, 3)}, {fid: p (N, 3)}): the placements of the frames ``frames`` of
    ``model`` at the configurations ``qs`` (one forward kinematics per configuration)."""
    import pinocchio as pin
    data = model.createData()
    R = {f: np.empty((len(qs), 3, 3)) for f in frames}
    p = {f: np.empty((len(qs), 3)) for f in frames}
    fk, update = pin.forwardKinematics, pin.updateFramePlacement
    for i, q in enumerate(qs):
        fk(model, data, q)
        for f in frames:
            M = update(model, data, f)
            R[f][i], p[f][i] = M.rotation, M.translation
    return R, p


class Chain(ABC):
    """One frame's pose in the readings on one model (``Kinematics.chain``).

    Attributes:
        n: the number of readings (``Kinematics.actuated``).
    """

    n: int

    @abstractmethod
    def poses(self, readings: np.ndarray):
        """(H (N, 4, 4) placements in the robot base frame, J (N, 6, n) local-twist
        Jacobians in the readings [m or rad per rad or m], ok (N,) bool: where the pose
        exists (a closed-loop robot's loops close)) at readings (N, n)."""


class Kinematics(ABC):
    """One robot's kinematics (``Robot.kinematics``).

    Attributes:
        robot: the robot it belongs to.
        closed: True for a closed-loop robot (for display and reports; callers do not
            branch on it: they call the methods below).
        actuated: the joints the readings set (a closed-loop robot's actuated joints, every
            movable one-dof joint of a tree), in reading order.
    """

    closed: bool = False

    def __init__(self, robot):
        self.robot = robot

    # ------------------------------------------------------------------ readings
    @property
    @abstractmethod
    def actuated(self) -> tuple:
        """Names of the joints a data set reads, in order."""

    @property
    def reading_names(self) -> list[str]:
        return list(self.actuated)

    #: how the readings' joints are called in messages ("joints", "actuated joints")
    reading_label: str = "joints"

    @abstractmethod
    def reference_configuration(self) -> np.ndarray:
        """The nominal configuration (nq,) at which the model is described."""

    @abstractmethod
    def bind(self, meas) -> np.ndarray:
        """(N, nq) configurations of a data set's readings (``Measurements.bind``)."""

    @abstractmethod
    def check_chain(self, frame: str) -> None:
        """Refuse a marker link the readings cannot place (ModelError)."""

    @abstractmethod
    def nominal_configurations(self, qs: np.ndarray, model=None, meas=None):
        """(model, (N, nq) configurations) of the nominal robot at bound readings ``qs``
        (``bind``): a tree's as they are (on ``model`` if given), a closed-loop robot's with
        its loops closed (on the nominal model; a pose where they do not close raises
        LoopNotClosed naming its row of ``meas``, the measurements ``qs`` are bound from)."""

    def nominal_link_poses(self, meas, frame_ids) -> tuple[dict, dict]:
        """The nominal robot's placements of the links ``frame_ids`` at the measurements'
        readings (``nominal_configurations``: a closed-loop robot's loops closed):
        ({fid: R (N, 3, 3)}, {fid: p (N, 3)}), made once per measurements, model and links
        (``meas.cache``): the closed-form frames and a tree's nominal-geometry problems on
        these measurements read the same (one forward kinematics per pose, not two)."""
        frames = tuple(sorted({int(f) for f in frame_ids}))

        def make():
            model, qs = self.nominal_configurations(meas.bind(self.robot), meas=meas)
            return link_placements(model, qs, frames)
        return meas.cached(("nominal_link_poses", frames), make, self.robot.model)

    @abstractmethod
    def close(self, readings: np.ndarray):
        """((N, nq) nominal configurations, (N,) bool: where they exist) at readings
        (N, len(actuated)) (a closed-loop robot: loops closed from the reference)."""

    def closed_loop(self):
        """The loop-closure solver (``loops.closure.ClosedLoop``) of the nominal model, closed
        at the reference (KincalError for a tree)."""
        from ..errors import KincalError
        raise KincalError(f"robot {self.robot.name!r} has no loops")

    # ------------------------------------------------------------------ sampling
    @abstractmethod
    def sample(self, n: int, rng: np.random.Generator, margin: float = 0.05,
               min_singularity: float = 0.05, refused: dict | None = None) -> np.ndarray:
        """(n, len(actuated)) readings within the limits shrunk by ``margin`` of the range
        (a closed-loop robot: where the loops close on the reference branch, clear of
        singularities by ``min_singularity``; ``refused`` gets the counts of refused
        draws by reason)."""

    def singularity(self, configurations: np.ndarray, threshold: float) -> dict | None:
        """How close configurations (N, nq) come to a singularity of the loops
        ({"closest", "pose", "threshold"}), or None (a tree has none of its own)."""
        return None

    def shape_joints(self, frame_ids) -> list[int]:
        """Ids of the one-dof joints whose axes make the robot's shape as markers on the
        frames ``frame_ids`` see it: a tree's chains from the root to the marker links
        (``diagnostics.axis_effects`` compares them before and after a calibration)."""
        model = self.robot.model
        out: set[int] = set()
        for f in frame_ids:
            out.update(j for j in model.supports[model.frames[f].parentJoint]
                       if j > 0 and model.joints[j].nv == 1)
        return sorted(out)

    # ------------------------------------------------------------------ link poses
    @abstractmethod
    def link_poses(self, prob, x: np.ndarray, qs: np.ndarray | None = None,
                   jacobian: bool = False):
        """World placements of the problem's marker links at parameters ``x``, and
        optionally their Jacobians in the geometric parameters (every elementary error of
        the problem's blocks: joint placements, loop frames, actuator zeros).

        Returns ({fid: R (N,3,3)}, {fid: p (N,3)}, {fid: J (N,6,n_geometric)} or None)."""

    @abstractmethod
    def closed_configurations(self, prob, x: np.ndarray) -> np.ndarray:
        """(N, nq) configurations of the problem's perturbed model at ``x``."""

    # ------------------------------------------------------------------ models
    @abstractmethod
    def error_blocks(self, model, meas) -> list:
        """A registry model's (``parameters.models.Model``) error blocks for this robot."""

    @property
    def declares_parameters(self) -> bool:
        """True where the description declares physical parameters (``<kincal:parameter>``)."""
        return False

    def ik_link(self) -> str | None:
        """The link whose pose a closed-form inverse kinematics inverts, or None."""
        return None

    # ------------------------------------------------------------------ one frame, commanded
    @abstractmethod
    def chain(self, model, dv: np.ndarray, frame_id: int) -> Chain:
        """The pose of one frame as a function of the readings on ``model`` (this robot's
        structure, e.g. a calibrated copy, with the tangent joint offsets ``dv`` added to the
        readings): a ``Chain`` whose ``poses`` gives placements and Jacobians in the readings
        (compensation's inverse kinematics)."""

    def closed_form_inverse(self, model, dv: np.ndarray, frame_id: int):
        """A function (R (N,3,3), p (N,3)) -> readings (N, n) [rad, m] inverting the pose of
        ``frame_id`` (robot base frame) in closed form on ``model``, or None where there is
        none (a tree; loops without a closed form)."""
        return None

    def require_serial(self, what: str) -> None:  # noqa: B027 (a hook: trees pass)
        """Raise InvalidArgument where ``what`` works on trees only."""

    # ------------------------------------------------------------------ display
    def at(self, readings=None):
        """(model, configuration) to draw: at ``readings`` or at the reference."""
        raise NotImplementedError

    def closures(self) -> list:
        """[(loop name, frame id a, frame id b)] of the loops' two closure frames (none for
        a tree), of the model ``at`` returns."""
        return []

    def closure_residual(self, q: np.ndarray) -> float:
        return 0.0

    def describe(self) -> str:
        """A short phrase for the robot's summary line (", 2 loops"; "" for a tree)."""
        return ""
