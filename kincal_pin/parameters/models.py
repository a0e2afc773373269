"""The registry of named error models (``params=``): one entry per model.

A model says which error blocks of this folder a robot gets (one builder for serial chains,
one for closed-loop robots: a missing builder is a model the robot's kind does not
support), whether a Gaussian prior comes with it, whether ``params="auto"`` considers it,
and its place in the simplicity order that breaks ties in the model choice. Everything that
lists or dispatches on model names reads this registry: ``problem.make_blocks`` and the
prior of ``build_problem``, the model choice (``selection``), ``calibrate``'s check of
``params`` and ``auto``'s candidates, and the command line's ``--params`` choices.

Adding a model is one entry in ``MODELS`` (``register``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import ModelError
from .base import ErrorModel, Parameter
from .compliance import JointCompliance
from .dh import DHErrors
from .joint_offsets import JointOffsets
from .joint_placement import JointPlacementErrors
from .loop_geometry import LoopGeometryErrors

#: prior standard deviation of a joint compliance in the ``compliant`` model [rad/(N m)]:
#: 1e-4, i.e. 0.57 deg under 100 N m
COMPLIANCE_PRIOR = 1e-4
#: default prior standard deviations of geometric errors (``shrunk``): length [m], angle [rad]
PRIOR = (1e-3, np.deg2rad(0.1))
#: the model without geometric errors (the frames alone): the baseline every calibration
#: fits first
FRAMES = "frames"

#: blocks(robot, measurements) -> the model's error blocks
Builder = Callable[..., list]
#: prior(geometric parameters, widths (length [m], angle [rad])) -> (n_geometric,) standard
#: deviations (inf: no prior on that parameter)
Prior = Callable[[list, tuple], np.ndarray]


@dataclass(frozen=True)
class Model:
    """One named error model.

    Attributes:
        name: its ``params=`` name.
        order: place in the simplicity order (lower: simpler) that breaks ties of the model
            choice after the effective parameter count.
        serial: builder of the error blocks of a serial robot, ``(robot, measurements) ->
            [ErrorModel]``; None: the model is not for serial robots (``serial_refusal``
            says why).
        closed_loop: the same for robots with loops; None: not for them
            (``closed_loop_refusal``).
        prior: standard deviations of a Gaussian prior on the geometric parameters, or None.
        prior_widths: the prior's widths are the (length, angle) ``prior=`` of ``calibrate``
            (default ``PRIOR``), and ``params="auto"`` chooses them by the folds
            (``selection.PRIOR_SCALES``).
        auto: ``params="auto"`` cross-validates it.
        offered: ``auto`` considers the model only for robots where this holds; elsewhere it
            is left out without a note (``physical``: robots that declare parameters).
        geometric: errors drawn by ``simulate``, studied by ``sensitivity`` and planned for by
            ``plan`` (a geometric model without prior or compliance).
        ik: the actuator-space residual (``residual="ik"``) applies: the model keeps the PUS
            legs' geometry.
        noise_rank: richest geometric models first (0, 1, ...): the first one a robot
            supports estimates the noise before the model choice (``fit.noise_sigmas``).
        description: one line for the command line's help.
    """

    name: str
    order: int
    serial: Builder | None = None
    closed_loop: Builder | None = None
    serial_refusal: str = ""
    closed_loop_refusal: str = ""
    prior: Prior | None = None
    prior_widths: bool = False
    auto: bool = True
    offered: Callable | None = None
    geometric: bool = False
    ik: bool = False
    noise_rank: int | None = None
    description: str = ""

    def blocks(self, robot, meas) -> list[ErrorModel]:
        """The model's error blocks for ``robot`` and the marker links of ``meas``
        (ModelError where the model does not apply): the robot's kinematics picks the
        serial or the closed-loop builder (``Kinematics.error_blocks``)."""
        return robot.kinematics.error_blocks(self, meas)

    def closed_loop_blocks(self, robot, meas) -> list[ErrorModel]:
        """The blocks of a closed-loop robot (``ClosedLoopKinematics.error_blocks``)."""
        if self.closed_loop is None:
            raise ModelError(self.closed_loop_refusal
                             or f"the {self.name!r} model is for serial robots")
        return self.closed_loop(robot, meas)

    def serial_blocks(self, robot, meas) -> list[ErrorModel]:
        """The blocks of a tree (``SerialKinematics.error_blocks``)."""
        if self.serial is None:
            raise ModelError(self.serial_refusal
                             or f"the {self.name!r} model is for closed-loop robots")
        return self.serial(robot, meas)

    def offered_for(self, robot) -> bool:
        return self.offered is None or bool(self.offered(robot))


# ---------------------------------------------------------------------------- builders
def _chain(robot, meas) -> list[int]:
    """Movable joints that move the measured links (union of their chains, model order)."""
    joints = set()
    for m in meas.markers:
        joints |= {j for j in robot.chain_joints(m.frame) if robot.model.joints[j].nv == 1}
    return sorted(joints)


def _single_chain(robot, meas) -> tuple[list[int], int]:
    chains = [(robot.chain_joints(m.frame), robot.frame_id(m.frame)) for m in meas.markers]
    chains.sort(key=lambda c: len(c[0]))
    longest, fid = chains[-1]
    for c, _ in chains:
        if c != longest[:len(c)]:
            raise ModelError("DH/MDH models need all markers on one serial chain; the marker "
                             "links lie on different branches: use params='full'")
    return [j for j in longest if robot.model.joints[j].nv == 1], fid


def _payload(robot, meas) -> dict:
    """{frame id: mass [kg]} of the payload at the first marker's link (``meas.payload_kg``)."""
    mass = meas.payload_kg
    return {robot.frame_id(m.frame): mass for m in meas.markers[:1]} if mass > 0 else {}


def _dh(beta: bool) -> Builder:
    def build(robot, meas):
        model = robot.model
        joints, fid = _single_chain(robot, meas)
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        return [DHErrors(model, joints, data.oMf[fid].translation.copy(), beta=beta)]
    return build


def _full(robot, meas):
    return [JointPlacementErrors(robot.model, _chain(robot, meas))]


def _compliant(robot, meas):
    chain = _chain(robot, meas)
    return [JointPlacementErrors(robot.model, chain),
            JointCompliance(robot.model, chain, meas.bind(robot), payload=_payload(robot, meas))]


def _loops(make) -> Builder:
    return lambda robot, meas: [make(robot.model, robot.kinematics.spec)]


# ---------------------------------------------------------------------------- priors
def geometric_prior(parameters: list[Parameter], widths: tuple) -> np.ndarray:
    """Every geometric parameter toward nominal: ``widths[0]`` [m] for lengths,
    ``widths[1]`` [rad] for the others."""
    return np.array([widths[0] if p.unit == "m" else widths[1] for p in parameters])


def compliance_prior(parameters: list[Parameter], widths: tuple) -> np.ndarray:
    """The compliances (small and positive in a physical joint) toward zero by
    ``COMPLIANCE_PRIOR``: undetermined ones stay near zero instead of fitting noise."""
    return np.array([COMPLIANCE_PRIOR if p.group == "compliance" else np.inf
                     for p in parameters])


_DH_LOOPS = ("the {!r} model is for serial chains; a closed-loop robot declares its physical "
             "parameters (params='physical') or takes every joint placement and loop frame "
             "(params='full')")

#: the registry, by name (``register`` adds one); read it through ``names``, ``get``,
#: ``candidates``
MODELS: dict[str, Model] = {m.name: m for m in (
    Model(FRAMES, 0, serial=lambda robot, meas: [], closed_loop=lambda robot, meas: [],
          ik=True, description="the sensor-to-base and marker frames alone (nominal geometry)"),
    Model("offsets", 1, serial=lambda robot, meas: [JointOffsets(robot.model, _chain(robot, meas))],
          closed_loop=_loops(LoopGeometryErrors.for_offsets), geometric=True, ik=True,
          noise_rank=2, description="one zero offset per joint"),
    Model("physical", 2, closed_loop=_loops(LoopGeometryErrors.for_physical),
          serial_refusal="the 'physical' model is the declared <kincal:parameter> elements of "
                         "a closed-loop robot; this robot has no loops: use full, dh or mdh",
          offered=lambda robot: robot.kinematics.declares_parameters,
          geometric=True, ik=True, noise_rank=1,
          description="the robot's declared <kincal:parameter>s (closed-loop robots)"),
    Model("full", 3, serial=_full, closed_loop=_loops(LoopGeometryErrors.for_full),
          geometric=True, noise_rank=0, description="six errors per joint placement"),
    Model("dh", 4, serial=_dh(False), closed_loop_refusal=_DH_LOOPS.format("dh"),
          geometric=True, description="Denavit-Hartenberg errors"),
    Model("mdh", 5, serial=_dh(True), closed_loop_refusal=_DH_LOOPS.format("mdh"),
          geometric=True, description="DH plus Hayati's beta"),
    Model("compliant", 6, serial=_compliant, prior=compliance_prior,
          closed_loop_refusal="the compliant model is for serial chains so far (its gravity "
                              "torques would need the loops' constraint forces)",
          description="full plus one compliance per joint (deflection = compliance x gravity "
                      "torque)"),
    Model("shrunk", 7, serial=_full, closed_loop=_loops(LoopGeometryErrors.for_full),
          prior=geometric_prior, prior_widths=True,
          description="full with a Gaussian prior toward the nominal model"),
)}


def names(**where) -> tuple[str, ...]:
    """The models' names in simplicity order; ``where``: only those whose attributes have
    these values (``names(geometric=True)``, ``names(auto=True)``)."""
    ms = sorted(MODELS.values(), key=lambda m: m.order)
    return tuple(m.name for m in ms if all(getattr(m, k) == v for k, v in where.items()))


def get(name: str) -> Model:
    """The model named ``name``; ModelError listing the registry's names otherwise."""
    try:
        return MODELS[name]
    except (KeyError, TypeError):
        raise ModelError(f"unknown error model {name!r}; choose one of: auto, "
                         + ", ".join(names())) from None


def register(model: Model) -> Model:
    """Add (or replace) a model in the registry."""
    MODELS[model.name] = model
    return model


def simplicity(name: str) -> int:
    """The model's place in the simplicity order (unknown names last)."""
    m = MODELS.get(name)
    return m.order if m is not None else len(MODELS) + 99


__all__ = ["COMPLIANCE_PRIOR", "FRAMES", "MODELS", "Model", "PRIOR", "compliance_prior",
           "geometric_prior", "get", "names", "register", "simplicity"]
