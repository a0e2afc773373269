"""Runs inside FIGAROH's own virtual environment (created by bench_figaroh.py): one
calibration of one data set with FIGAROH 1.0.2's BaseCalibration, as its UR10 example does
(full_params, SE3 log-map residuals, its default solve), timed in-process, and the position
errors of the calibrated model on the training and held-out CSVs. Prints one JSON line.

    python figaroh_worker.py JOB.json
JOB: {"urdf", "train", "validation" (or null), "joints", "tool_link", "ref_joint",
      "orientation": bool, "n_train", "config_out"}
"""

import json
import sys
import time

import numpy as np
import yaml
from figaroh.calibration.base_calibration import BaseCalibration
from figaroh.calibration.calibration_tools import calc_updated_fkm
from figaroh.calibration.data_loader import load_data
from figaroh.tools.load_robot import load_robot


class Calibration(BaseCalibration):
    def __init__(self, robot, config_file):
        super().__init__(robot, config_file)
        # both frames unknown, estimated with the joints (as kincal_pin does); the unified
        # parser of 1.0.2 leaves these two keys to the caller
        self.calib_config["known_baseframe"] = False
        self.calib_config["known_tipframe"] = False

    def cost_function(self, var):
        pee = calc_updated_fkm(self.model, self.data, var, self.q_measured, self.calib_config)
        res = self._compute_logmap_residuals(self.PEE_measured, pee)
        return self.apply_measurement_weighting(res, pos_weight=1.0, orient_weight=0.5)


def config(job):
    dof = [True, True, True] + [bool(job["orientation"])] * 3
    return {
        "robot": {"name": "robot", "properties": {"joints": {"active_joints": job["joints"]}}},
        "tasks": {"calibration": {
            "enabled": True, "type": "kinematic_calibration",
            "parameters": {"calibration_level": "full_params", "include_non_geometric": False},
            "kinematics": {"base_frame": "universe", "tool_frame": job["tool_link"]},
            "measurements": {
                "markers": [{"name": "marker", "reference_joint": job["ref_joint"],
                             "measurable_dof": dof, "sensor_type": "mocap"}],
                "poses": {"base_pose": [0.0] * 6, "tool_pose": [0.0] * 6}},
            "data": {"source_file": job["train"], "number_of_samples": job["n_train"]}}}}


def position_rms(model, data, var, calib_config, csv):
    cfg = dict(calib_config)
    pee_m, q = load_data(csv, model, cfg)
    pee = calc_updated_fkm(model, data, var, q, cfg)
    n, k = cfg["NbSample"], cfg["calibration_index"]
    d = (pee - pee_m).reshape(-1, k, n)[:, :3]  # marker, component, sample
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))


def main():
    job = json.load(open(sys.argv[1]))
    with open(job["config_out"], "w") as f:
        yaml.safe_dump(config(job), f)
    robot = load_robot(job["urdf"], load_by_urdf=True)
    t = time.perf_counter()
    cal = Calibration(robot, job["config_out"])
    cal.initialize()
    cal.solve(enable_logging=False, plotting=False, save_results=False)
    seconds = time.perf_counter() - t
    var = np.asarray(cal.LM_result.x, float)
    out = {"seconds": seconds, "n_parameters": int(var.size),
           "train_position_rms_m": position_rms(cal.model, cal.data, var, cal.calib_config,
                                                job["train"])}
    if job.get("validation"):
        out["validation_position_rms_m"] = position_rms(cal.model, cal.data, var, cal.calib_config,
                                                        job["validation"])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
