"""The corrected joint origins as YAML, for descriptions whose xacro reads its joint origins
from a file (as UR's ``default_kinematics.yaml``, read with ``xacro.load_yaml``).

One entry per joint of the description, in the form of that file (x y z [m], roll pitch yaw
[rad], URDF's fixed-axis rpy, joint offsets folded in), under ``kinematics`` the corrected
origin and under ``delta`` corrected minus nominal, component by component (the corrected
rpy taken nearest the nominal's, so a small correction reads small). ``frames`` holds the
markers and the sensor frame, each on its URDF link. A xacro reads an origin as::

    <xacro:property name="k" value="${xacro.load_yaml('robot_calibrated.yaml')['kinematics']}"/>
    <origin xyz="${k['joint1']['x']} ${k['joint1']['y']} ${k['joint1']['z']}"
            rpy="${k['joint1']['roll']} ${k['joint1']['pitch']} ${k['joint1']['yaw']}"/>
"""

from __future__ import annotations

import os

import yaml

from ..io.files import atomic_write_text
from ..rotations import matrix_to_rpy
from .corrections import corrections

_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def _entry(xyz, rpy) -> dict:
    return {k: float(v) for k, v in zip(_KEYS, [*xyz, *rpy], strict=True)}


def origins_dict(result, add_frames: bool = True) -> dict:
    """The file's content (see the module docstring)."""
    cor = corrections(result, add_frames)
    kin, delta = {}, {}
    for jo in cor.joints:
        rpy = jo.corrected_rpy()
        kin[jo.name] = _entry(jo.corrected.translation, rpy)
        delta[jo.name] = _entry(jo.corrected.translation - jo.nominal.translation,
                                rpy - jo.nominal_rpy)
    frames = {f.name: {"parent": f.parent, **_entry(f.placement.translation,
                                                   matrix_to_rpy(f.placement.rotation))}
              for f in cor.frames}
    return {"robot": result.robot.name, "model": result.params, "kinematics": kin,
            "delta": delta, "frames": frames}


def export_origins_yaml(result, path: str | os.PathLike, overwrite: bool = False,
                        add_frames: bool = True):
    """Write the corrected joint origins of ``result`` as YAML to ``path``; returns the path
    written. The result is not changed, no input is replaced (``kincal_pin.io.files``)."""
    d = origins_dict(result, add_frames)
    head = (f"# corrected joint origins of {d['robot']} by kincal_pin "
            f"{__import__('kincal_pin').__version__}: model '{result.params}', "
            f"{result.n_train} poses\n"
            "# x y z [m], roll pitch yaw [rad] (URDF <origin rpy>: about fixed x, y, z); "
            "joint offsets folded in\n"
            "# kinematics: each joint's corrected <origin>; delta: corrected - nominal per "
            "component;\n# frames: markers and sensor, fixed on their parent link\n")
    text = head + yaml.safe_dump(d, sort_keys=False, default_flow_style=None, width=1000)
    return atomic_write_text(path, text, overwrite=overwrite, protect=result.input_files())


