"""The result file's schema (kincal_pin/result_schema.py): the pydantic models are the one
source for writing, reading and the published JSON Schema. Oracles: the ``jsonschema``
package (an independent validator) on the committed docs/result.schema.json, and files
edited by hand here."""

import copy
import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from pydantic import BaseModel

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.result_schema import (
    ResultFile,
    ResultFileError,
    check_result,
    json_schema_text,
    load_result,
)
from kincal_pin.view.data import ResultData

SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "result.schema.json"


@pytest.fixture(scope="module")
def written(cmm):
    """A result with validation data and orientation-free markers, as the writer writes it."""
    sim = kp.simulate(cmm, 30, {1: "tip"}, orientation=False, seed=4)
    val = kp.simulate(cmm, 10, {1: "tip"}, orientation=False, seed=5, errors=sim.truth,
                      base=sim.base, marker_placements=sim.markers)
    res = kp.calibrate(cmm, sim.measurements, params="auto", validation=val.measurements)
    return json.loads(json.dumps(res.to_dict()))


def test_the_committed_json_schema_is_the_generated_one():
    assert SCHEMA.read_text() == json_schema_text(), (
        "docs/result.schema.json is stale: run `.venv/bin/python scripts/result_schema.py`")


def test_every_written_key_is_declared_and_the_published_schema_accepts_the_file(written):
    def extras(m, path="") -> list:
        out = [f"{path}.{k}" for k in (m.model_extra or {})]
        for name in type(m).model_fields:
            v = getattr(m, name)
            for i, x in (enumerate(v) if isinstance(v, list) else
                         v.items() if isinstance(v, dict) else [(None, v)]):
                if isinstance(x, BaseModel):
                    out += extras(x, f"{path}.{name}" + ("" if i is None else f"[{i}]"))
        return out
    model = ResultFile.model_validate(written)
    assert extras(model) == []
    assert written["selection"] is not None and written["data"]["validation"] is not None
    schema = json.loads(SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(written, schema)
    bad = copy.deepcopy(written)
    bad["sigmas"]["position_m"] = "1 mm"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_a_file_of_an_earlier_writer_still_reads(written, tmp_path, capsys):
    """Keys recorded later (residual, uncertainty, payload, targets, diagnostics, the tie, the
    solver's totals, the per-pose uncertainty) absent: the file reads, the report and the
    viewer's data are made."""
    old = copy.deepcopy(written)
    for k in ("residual", "uncertainty", "targets", "diagnostics", "kincal_pin_version"):
        del old[k]
    del old["frames_only"]["targets"], old["selection"]["tie"]
    del old["identifiability"]["blind_spots"]
    for m in old["metrics"].values():
        del m["train_uncertainty"], m["validation_uncertainty"]
    for split in ("train", "validation"):
        del old["data"][split]["payload_kg"]
    for k in [k for k in old["solver"] if k.startswith("total_") or k == "dof"]:
        del old["solver"][k]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    assert load_result(path) == old  # read as written
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 0
    assert (tmp_path / "r.html").stat().st_size > 0
    view = ResultData.from_json(path)  # what `kincal view` draws from
    assert set(view.splits) == {"train", "validation"}


def _edit(d, path, value=None, delete=False):
    d = copy.deepcopy(d)
    *head, last = path
    node = d
    for k in head:
        node = node[k]
    if delete:
        del node[last]
    else:
        node[last] = value
    return d


@pytest.mark.parametrize("path,value,delete,message", [
    (("data", "train", "markers", 0, "position_m"), None, True,
     "key 'data.train.markers[0].position_m' missing"),
    (("data", "train", "q_rad", 3, 1), "0.1", False,
     "key 'data.train.q_rad[3][1]': expected a number, got '0.1'"),
    (("data", "train", "q_rad", 3), [0.1, 0.2], False,
     "key 'data.train.q_rad': row 3 is not 3 numbers"),
    (("data", "validation", "markers", 0, "position_m", 2), [0, 0, 1e300], False,
     "key 'data.validation.markers[0].position_m[2]': 1e+300 is beyond any physical value"),
    (("metrics", "frames", "validation_per_pose", "position_m"), [0.1], False,
     "key 'metrics.frames.validation_per_pose.position_m': expected a list of 10 numbers"),
    (("metrics", "calibrated", "validation_uncertainty"), [0.5], False,
     "key 'metrics.calibrated.validation_uncertainty': expected a list of 10 numbers"),
    (("sigmas", "orientation_rad"), -1, False, "key 'sigmas.orientation_rad': expected a positive"),
    (("sigmas", "estimated_from_residuals"), 1, False,
     "key 'sigmas.estimated_from_residuals': expected true/false, got 1"),
    (("identifiability", "condition_number"), float("inf"), False,
     "key 'identifiability.condition_number': expected a finite number, got inf"),
    (("identifiability", "condition_number"), None, True,
     "key 'identifiability.condition_number' missing"),
    (("selection", "candidates", 0, "kind"), 3, False,
     "key 'selection.candidates[0].kind': expected a string, got 3"),
    (("marker_on_link", "1", "matrix", 0, 0), 2.0, False,
     "key 'marker_on_link.1.matrix': the rotation part is not orthonormal"),
    (("frames_only", "base_in_sensor", "xyz_m"), None, True,
     "key 'frames_only.base_in_sensor.xyz_m' missing"),
    (("params",), "bogus", False, "key 'params': 'bogus' is not one of"),
    (("residual",), "joint", False, "key 'residual': Input should be 'pose' or 'ik'"),
    (("data", "train", "payload_kg"), -1, False,
     "key 'data.train.payload_kg': expected a mass >= 0 [kg], got -1"),
    (("robot", "load", "xacro_args"), {"a": 1}, False,
     "key 'robot.load.xacro_args.a': expected a string, got 1"),
    (("schema_version",), 2, False, "schema_version 2; this kincal_pin reads version 1"),
])
def test_a_bad_file_is_one_error_naming_the_key(written, path, value, delete, message):
    with pytest.raises(ResultFileError) as e:
        check_result(_edit(written, path, value, delete), "r.json")
    text = str(e.value)
    assert text.startswith("r.json: not a valid kincal result file: ") and "\n" not in text
    assert message in text, text


def test_the_cli_says_it_in_one_line(written, tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_edit(written, ("data", "train", "joint_names", 1), 7)))
    assert main(["report", str(path), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"kincal: error: {path}: not a valid kincal result file: key "
                   "'data.train.joint_names[1]': expected a string, got 7"]
    assert not (tmp_path / "r.html").exists()


def test_writing_goes_through_the_models(written):
    """Numbers come out as JSON numbers (an integer count stays one), nothing is lost."""
    again = ResultFile.model_validate(written).model_dump(mode="json")
    assert again == written
    assert isinstance(written["n_train_poses"], int) and written["n_train_poses"] == 30
    assert np.asarray(written["data"]["train"]["q_rad"]).shape == (30, 3)


def test_no_identifiable_parameter_is_a_null_condition_number(written, tmp_path):
    """An infinite condition number (nothing identifiable) is written as null, which JSON
    can hold, and the report says what it means."""
    from kincal_pin.view.report import render_html, render_markdown
    d = _edit(written, ("identifiability", "condition_number"), None)
    check_result(d)
    assert "condition number infinite (no identifiable parameter)" in render_html(d, {})
    assert "condition number infinite" in render_markdown(d, {}, tmp_path)
