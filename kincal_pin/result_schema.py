"""The result file's schema, as pydantic models: one source for writing, reading and the
published JSON Schema (``docs/result.schema.json``, generated from :class:`ResultFile`).

``CalibrationResult.to_dict`` builds its dict through :func:`dump_result` (so a file we write
is one we read back); :func:`load_result` reads a file through the same models. A result file
is input too (``kincal view``, ``kincal report``): someone may have edited or truncated it.
The models check every key that the viewer and the report use, and the shapes that tie them
together (joint readings N x J, positions N x 3, per-pose figures N), so that a bad file ends
in one error naming the key, e.g. ``result.json: not a valid kincal result file: key
'data.train.markers[0].position_m': expected 23 rows of 3 numbers``.

Files written before a key was recorded (``residual``, ``uncertainty``, ``payload_kg``,
``targets``, ``diagnostics``, ``selection.tie``) read with that key's default.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from .errors import KincalError

SCHEMA_VERSION = 1

#: a larger result file is refused before it is read. Measured: a UR10 result (full model,
#: positions and orientations) takes 1.06 kB per training pose with as many validation
#: poses, so this is about 240 000 poses; json.loads holds 2.5 times the file's size
MAX_RESULT_BYTES = 256 * 10**6

#: the largest magnitude a result file's parameter values, translations, joint readings and
#: measured coordinates may have [m, rad, or the parameter's unit]: far beyond any robot or
#: calibration, and below where the rebuilt model breaks down (as ``dataset.MAGNITUDE_BOUND``)
MAGNITUDE_BOUND = 1e6

#: largest |R^T R - I| entry of a placement's rotation part
_ORTHONORMAL_TOLERANCE = 1e-6


class ResultFileError(KincalError):
    """A result file that is missing, not JSON, of another version, or malformed."""


def _bad(message: str, at: str = "") -> PydanticCustomError:
    """A check's failure: ``message``, at the sub-key ``at`` (".x", "[3]") of where it ran."""
    return PydanticCustomError("kincal", "{message}", {"message": message, "at": at})


def _beyond(v: float) -> str:
    return (f"{v:.6g} is beyond any physical value (|value| <= {MAGNITUDE_BOUND:g} "
            "[m, rad])")


# ----------------------------------------------------------------------------- field types

#: a finite number (JSON's ints included, true/false not)
Number = Annotated[float, Strict(), AllowInfNan(False)]
Integer = Annotated[int, Strict()]
Flag = Annotated[bool, Strict()]
Text = Annotated[str, Strict()]


def _positive(v: float) -> float:
    if v <= 0:
        raise _bad(f"expected a positive number, got {v!r}")
    return v


def _non_negative(v: float) -> float:
    if v < 0:
        raise _bad(f"expected a number >= 0, got {v!r}")
    return v


def _mass(v: float) -> float:
    if v < 0:
        raise _bad(f"expected a mass >= 0 [kg], got {v!r}")
    return v


def _bounded_row(row: list) -> list:
    for v in row:
        if abs(v) > MAGNITUDE_BOUND:
            raise _bad(_beyond(v))
    return row


Positive = Annotated[Number, AfterValidator(_positive)]
NonNegative = Annotated[Number, AfterValidator(_non_negative)]
#: one row of a matrix of measured or read values [m, rad], each within MAGNITUDE_BOUND
BoundedRow = Annotated[list[Number], AfterValidator(_bounded_row)]


class _Model(BaseModel):
    # keys a later version adds are kept, not refused (tests/test_result_schema.py checks
    # that the writer writes no key the models do not declare)
    model_config = ConfigDict(extra="allow")


def _rows(rows: list, n: int | None, cols: int, key: str) -> None:
    """``rows`` is ``n`` (any, if None) rows of ``cols`` numbers, else fail naming ``key``."""
    if n is not None and len(rows) != n:
        raise _bad(f"expected {n} rows of {cols} numbers", key)
    for i, r in enumerate(rows):
        if len(r) != cols:
            raise _bad(f"row {i} is not {cols} numbers", key)


# ----------------------------------------------------------------------------- the robot

class LoadArguments(_Model):
    """How to load the robot again (``Robot.load_args``)."""
    source: Text
    package_dirs: list[Text] = []
    xacro_args: dict[str, Text] = {}


class RobotInfo(_Model):
    name: Text
    source: Text
    urdf_path: Text | None = None
    joints: list[Text] = []
    load: LoadArguments
    #: SHA-256 of the description the result was computed on (``Robot.description_sha256``):
    #: what ``compensate`` checks a robot against; absent in files of older versions
    description_sha256: Text | None = None


class MarkerInfo(_Model):
    index: Integer
    link: Text
    orientation: Flag


class Sigmas(_Model):
    """The weights used: noise of a position [m] and an orientation [rad]."""
    position_m: Positive
    orientation_rad: Positive
    estimated_from_residuals: Flag


class Dropped(_Model):
    name: Text
    reason: Text
    combined_with: list[tuple[Text, Number]]


class Identifiability(_Model):
    n_requested: Integer
    rank: Integer
    #: of the column-normalized Jacobian of the identifiable parameters; null if there is
    #: none (infinite)
    condition_number: Number | None = Field(...)
    dropped: list[Dropped]
    #: per tool-point kind, what its rows cannot see
    blind_spots: dict[str, Text] = {}
    #: how the parameters not identifiable are held: at nominal ("base") or at their
    #: least-norm share ("minimum-norm"), and the chi-square that gained on the training rows
    representation: Literal["base", "minimum-norm"] = "base"
    representation_gain: NonNegative = 0.0


class Uncertainty(_Model):
    ok: Flag
    problem: Text


class Parameter(_Model):
    """One requested parameter: value and standard error [its unit]."""
    name: Text
    value: Number
    std: Number | None = None
    unit: Text
    group: Text
    identifiable: Flag

    @model_validator(mode="after")
    def _physical(self):
        if abs(self.value) > MAGNITUDE_BOUND:
            raise _bad(f"{self.value:.6g} is no physical correction of {self.name!r} "
                       f"(|value| <= {MAGNITUDE_BOUND:g} [m, rad])", ".value")
        return self


class Placement(_Model):
    """A rigid placement: the 4 x 4 homogeneous matrix [m], with its xyz [m] and rpy [rad]."""
    matrix: list[list[Number]]
    xyz_m: list[Number]
    rpy_rad: list[Number]

    @model_validator(mode="after")
    def _rigid(self):
        H = self.matrix
        _rows(H, 4, 4, ".matrix")
        for i in range(3):
            for j in range(3):
                dot = sum(H[k][i] * H[k][j] for k in range(3))
                if abs(dot - (i == j)) > _ORTHONORMAL_TOLERANCE:
                    raise _bad("the rotation part is not orthonormal", ".matrix")
        if any(abs(a - b) > 1e-9 for a, b in zip(H[3], (0, 0, 0, 1), strict=False)):
            raise _bad("last row must be 0 0 0 1", ".matrix")
        for i in range(3):
            if abs(H[i][3]) > MAGNITUDE_BOUND:
                raise _bad(_beyond(H[i][3]), f".matrix[{i}]")
        for key in ("xyz_m", "rpy_rad"):
            if len(getattr(self, key)) != 3:
                raise _bad("expected a list of 3 numbers", f".{key}")
        return self


def _targets(targets: dict) -> dict:
    for name, v in targets.items():
        if len(v) not in (3, 4):
            raise _bad("expected 3 (a point) or 4 (a plane) numbers", f".{name}")
    return targets


#: the tool-point kinds' targets (a plane: unit normal and offset [m]; a point [m])
Targets = Annotated[dict[str, list[Number]], AfterValidator(_targets)]


class FramesOnly(_Model):
    """The frames-only fit (nominal geometry): the fair "before"."""
    base_in_sensor: Placement
    marker_on_link: dict[str, Placement]
    targets: Targets = {}


# ----------------------------------------------------------------------------- measurements

class MeasuredMarker(_Model):
    """One marker's measurements: positions [m] and rpy [rad] (N x 3 each, or null), or a
    tool-point marker's contact kind, targets and distances [m] (N each)."""
    index: Integer
    frame: Text
    position_m: list[BoundedRow] | None = None
    rpy_rad: list[BoundedRow] | None = None
    contact: Literal["plane", "point", "distance"] | None = None
    target: list[Number] | None = None
    distance_m: list[Number] | None = None

    def check(self, n: int) -> None:
        """The shapes for ``n`` poses."""
        if self.contact is not None:
            if self.target is None:
                raise _bad("expected a list of numbers", ".target")
            if len(self.target) != n:
                raise _bad(f"expected a list of {n} numbers", ".target")
            if self.contact == "distance" and self.distance_m is None:
                raise _bad("expected a list of numbers", ".distance_m")
            if self.distance_m is not None and len(self.distance_m) != n:
                raise _bad(f"expected a list of {n} numbers", ".distance_m")
            return
        for key in ("position_m", "rpy_rad"):
            if key not in self.model_fields_set:
                raise PydanticCustomError("missing", "Field required", {"at": f".{key}"})
            if getattr(self, key) is not None:
                _rows(getattr(self, key), n, 3, f".{key}")
        if self.position_m is None and self.rpy_rad is None:
            raise _bad("neither position_m nor rpy_rad")


class MeasurementData(_Model):
    """Joint readings [rad or m] (N x J) and the markers' measurements of one split."""
    source: Text = "result file"
    joint_names: list[Text]
    q_rad: list[BoundedRow]
    #: the payload [kg] at the first marker's frame (files before it was recorded: none)
    payload_kg: Annotated[Number, AfterValidator(_mass)] = 0.0
    markers: list[MeasuredMarker]

    @model_validator(mode="after")
    def _shapes(self):
        if not self.q_rad:
            raise _bad("expected a non-empty list of rows", ".q_rad")
        _rows(self.q_rad, None, len(self.joint_names), ".q_rad")
        if not self.markers:
            raise _bad("no marker", ".markers")
        for i, mk in enumerate(self.markers):
            try:
                mk.check(len(self.q_rad))
            except PydanticCustomError as exc:
                ctx = exc.context or {}
                raise PydanticCustomError(exc.type, exc.message_template,
                                          {**ctx, "at": f".markers[{i}]{ctx.get('at', '')}"}) \
                    from None
        return self

    @property
    def n(self) -> int:
        return len(self.q_rad)


class Data(_Model):
    train: MeasurementData
    validation: MeasurementData | None = None


# ----------------------------------------------------------------------------- solver, metrics

class Solver(_Model):
    converged: Flag
    message: Text
    nfev: Integer
    cost: Number
    #: the cost at each Jacobian evaluation
    history: list[Number]
    #: residual degrees of freedom
    dof: Integer | None = None
    #: the whole calibration: residual evaluations (every fit, fold and metric)
    total_residual_evaluations: Integer | None = None
    #: the whole calibration's wall time [s]
    total_wall_time_s: Number | None = None


class Stats(_Model):
    """Of the absolute error: root mean square, mean, max, standard deviation [m or rad]."""
    rms: Number
    mean: Number
    max: Number
    std: Number


class PositionFigures(_Model):
    norm: Stats
    x: Stats
    y: Stats
    z: Stats


class OrientationFigures(_Model):
    norm: Stats
    rx: Stats
    ry: Stats
    rz: Stats


class Figures(_Model):
    """ISO-9283-style figures of one model on one split (markers pooled)."""
    n_poses: Integer | None = None
    position_m: PositionFigures | None = Field(...)
    orientation_rad: OrientationFigures | None = Field(...)


class PerPose(_Model):
    """The error norm per pose [m] and the angle per pose [rad] (N each, or null)."""
    position_m: list[Number] | None = Field(...)
    orientation_rad: list[Number] | None = Field(...)


class ModelFigures(_Model):
    train: Figures | None = Field(...)
    validation: Figures | None = None
    train_per_pose: PerPose
    validation_per_pose: PerPose | None = None
    #: the calibrated model's own uncertainty per pose [noise sigmas] (with validation data;
    #: training poses: each left out)
    train_uncertainty: list[NonNegative] | None = None
    validation_uncertainty: list[NonNegative] | None = None


class Metrics(_Model):
    """The figures of the nominal, frames-only and calibrated models."""
    nominal: ModelFigures
    frames: ModelFigures
    calibrated: ModelFigures


# ----------------------------------------------------------------------------- model selection

class Candidate(_Model):
    """One candidate error model's cross-validation score (noise sigmas) and figures."""
    kind: Text
    score: Number | None = Field(...)
    score_se: Number | None = None
    n_parameters: Integer | None = None
    n_identifiable: Integer | None = None
    n_effective: Number | None = None
    position_rms_m: Number | None = None
    orientation_rms_rad: Number | None = None
    note: Text = ""

    @model_validator(mode="after")
    def _scored(self):
        if self.score is not None:
            for key in ("position_rms_m", "n_parameters", "n_identifiable", "n_effective",
                        "score_se"):
                if getattr(self, key) is None:
                    raise PydanticCustomError("missing", "Field required", {"at": f".{key}"})
        return self


class ScoreUnits(_Model):
    position_m: Number
    orientation_rad: Number


class ShrunkPrior(_Model):
    length_m: Number
    angle_rad: Number


class Selection(_Model):
    scheme: Text
    chosen: Text
    candidates: list[Candidate]
    tie: list[Text] = []
    rule: Text | None = None
    one_se_choice: Text | None = None
    score_units: ScoreUnits | None = None
    shrunk_prior: ShrunkPrior | None = None


class Diagnostic(_Model):
    code: Text | None = None
    message: Text


# ----------------------------------------------------------------------------- the file

class ResultFile(_Model):
    """A kincal_pin result file (``CalibrationResult.to_json``), version 1. SI units; keys
    say ``_m``, ``_rad``, ``_kg``, ``_s``."""
    schema_version: Literal[1]
    kincal_pin_version: Text | None = None
    robot: RobotInfo
    #: the error model (``kincal_pin.parameters.models``)
    params: Text
    residual: Literal["pose", "ik"] = "pose"
    n_train_poses: Integer
    n_validation_poses: Integer
    markers: list[MarkerInfo]
    sigmas: Sigmas
    identifiability: Identifiability
    uncertainty: Uncertainty | None = None
    parameters: list[Parameter]
    correlations: list[tuple[Text, Text, Number]]
    base_in_sensor: Placement
    marker_on_link: dict[str, Placement]
    targets: Targets = {}
    frames_only: FramesOnly
    data: Data
    solver: Solver
    metrics: Metrics
    selection: Selection | None = None
    notes: list[Text]
    diagnostics: list[Diagnostic] = []

    @model_validator(mode="after")
    def _consistent(self):
        from .parameters import models
        if self.params not in models.MODELS:
            raise _bad(f"{self.params!r} is not one of {', '.join(models.names())}", "params")
        unreliable = self.uncertainty is not None and not self.uncertainty.ok
        for i, p in enumerate(self.parameters):
            if p.identifiable and p.std is None and not unreliable:
                raise _bad("expected a finite number, got None", f"parameters[{i}].std")
        indices = sorted(str(m.index) for m in self.markers)
        for name, table in (("marker_on_link", self.marker_on_link),
                            ("frames_only.marker_on_link", self.frames_only.marker_on_link)):
            if sorted(table) != indices:
                raise _bad(f"markers {sorted(table)} do not match the markers {indices}", name)
        sizes = {"train": self.data.train.n}
        if self.data.validation is not None:
            sizes["validation"] = self.data.validation.n
        for split in sizes:
            got = sorted(str(m.index) for m in getattr(self.data, split).markers)
            if got != indices:
                raise _bad(f"markers {got} do not match the markers {indices}",
                           f"data.{split}.markers")
        for model in ("nominal", "frames", "calibrated"):
            m = getattr(self.metrics, model)
            for split in sizes:
                pp = getattr(m, f"{split}_per_pose")
                for key in ("position_m", "orientation_rad"):
                    v = None if pp is None else getattr(pp, key)
                    if v is not None and len(v) != sizes[split]:
                        raise _bad(f"expected a list of {sizes[split]} numbers",
                                   f"metrics.{model}.{split}_per_pose.{key}")
                u = getattr(m, f"{split}_uncertainty")
                if u is not None and len(u) != sizes[split]:
                    raise _bad(f"expected a list of {sizes[split]} numbers",
                               f"metrics.{model}.{split}_uncertainty")
        return self


# ----------------------------------------------------------------------------- reading, writing

_EXPECTED = {"float_type": "expected a number", "finite_number": "expected a finite number",
             "int_type": "expected an integer", "bool_type": "expected true/false",
             "string_type": "expected a string", "list_type": "expected a list",
             "tuple_type": "expected a list", "dict_type": "expected an object",
             "model_type": "expected an object", "model_attributes_type": "expected an object"}


def _path(loc, at: str = "") -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    if at and not at.startswith((".", "[")) and out:
        at = "." + at
    return (out + at).lstrip(".")


def _describe(error: Mapping[str, Any]) -> str:
    """One line for pydantic's first error: the key's path and what is wrong with it."""
    ctx = error.get("ctx") or {}
    key = _path(error["loc"], ctx.get("at", ""))
    kind = error["type"]
    if kind == "missing":
        return f"key {key!r} missing"
    if kind == "kincal":
        return f"key {key!r}: {ctx['message']}" if key else ctx["message"]
    value = error.get("input")
    if kind in _EXPECTED:
        got = (f"{value!r:.60}" if kind == "finite_number" or not isinstance(value, (dict, list))
               else type(value).__name__)
        return f"key {key!r}: {_EXPECTED[kind]}, got {got}"
    return f"key {key!r}: {error['msg']}"


def parse_result(d, source: str = "result") -> ResultFile:
    """The result file's models from its dict; raise ResultFileError naming ``source`` and
    the first bad key."""
    def fail(why: str):
        return ResultFileError(f"{source}: not a valid kincal result file: {why}")
    if not isinstance(d, dict):
        raise fail("the top level is not a JSON object")
    if "schema_version" not in d:
        raise fail("key 'schema_version' missing")
    if d["schema_version"] != SCHEMA_VERSION or isinstance(d["schema_version"], bool):
        raise fail(f"schema_version {d['schema_version']!r:.40}; this kincal_pin reads "
                   f"version {SCHEMA_VERSION}")
    try:
        return ResultFile.model_validate(d)
    except ValidationError as exc:
        raise fail(_describe(exc.errors(include_url=False)[0])) from None


def check_result(d, source: str = "result") -> dict:
    """Validate a result dict; raise ResultFileError naming ``source`` and the bad key.
    Returns ``d`` as it was (the keys of an older file as written)."""
    parse_result(d, source)
    return d


def validate(d) -> None:
    """Raise ResultFileError naming the first key that is missing or malformed."""
    parse_result(d)


def dump_result(fields: dict) -> dict:
    """The JSON-ready dict of a result file from its fields, through the models (what is
    written is what ``load_result`` reads); a writer's mistake ends in ResultFileError."""
    return parse_result({"schema_version": SCHEMA_VERSION, **fields},
                        "the result being written").model_dump(mode="json")


def json_schema() -> dict:
    """The result file's JSON Schema (draft 2020-12), as published in docs/result.schema.json."""
    schema = ResultFile.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://kincal-pin.org/result.schema.json", **schema}


def json_schema_text() -> str:
    return json.dumps(json_schema(), indent=1, sort_keys=True) + "\n"


def load_result(path: str | os.PathLike) -> dict:
    """Read and validate a result file (``CalibrationResult.to_json``)."""
    from .io.files import InputFileError, read_input_bytes

    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path}: no such result file")
    if path.is_dir():
        raise ResultFileError(f"{path}: is a folder, not a result file")
    try:  # a regular file only (a pipe or a device would block or never end), of bounded size
        raw = read_input_bytes(path, "result file", MAX_RESULT_BYTES,
                               "; to read it deliberately, raise "
                               "kincal_pin.result_schema.MAX_RESULT_BYTES")
    except InputFileError as exc:
        raise ResultFileError(str(exc)) from None
    try:
        d = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ResultFileError(f"{path}: not a text file (expected a kincal result .json)") from None
    except RecursionError:
        raise ResultFileError(f"{path}: not a kincal result file: its JSON is nested too "
                              "deeply") from None
    except json.JSONDecodeError as exc:
        raise ResultFileError(f"{path}: not JSON: {exc.msg} at line {exc.lineno}, column "
                              f"{exc.colno}") from None
    return check_result(d, str(path))


__all__ = ["MAGNITUDE_BOUND", "MAX_RESULT_BYTES", "ResultFile", "ResultFileError",
           "SCHEMA_VERSION", "check_result", "dump_result", "json_schema", "load_result",
           "parse_result"]
