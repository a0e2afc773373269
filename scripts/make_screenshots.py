#!/usr/bin/env python3
"""Regenerate the screenshots of docs/: a serial robot (UR10, example-robot-data meshes) and a
seed robot (cmm3dof, drawn from its kinematics), each after a simulated calibration.

    python scripts/make_screenshots.py [OUT_DIR]     # default docs/
"""

import sys
import tempfile
from pathlib import Path

import kincal_pin as kp
from kincal_pin.cli import main as kincal

out = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "docs")
out.mkdir(parents=True, exist_ok=True)
with tempfile.TemporaryDirectory() as tmp:
    for name, link, orientation, n in (("ur10", "tool0", True, 60), ("cmm3dof", "tip", False, 40)):
        robot = kp.load_robot(name)
        sim = kp.simulate(robot, n, {1: link}, orientation=orientation, seed=0)
        res = kp.calibrate(robot, sim.measurements, params="auto")
        js = res.to_json(Path(tmp) / f"{name}.json")
        kincal(["view", str(js), "--png", str(out / f"view_{name}.png"), "--overwrite"])
        kincal(["report", str(js), "-o", str(Path(tmp) / f"{name}.html")])
        from kincal_pin.view.browser import screenshot
        screenshot(Path(tmp) / f"{name}.html", out / f"report_{name}.png", size=(1000, 1500))
