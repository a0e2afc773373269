#!/usr/bin/env python3
"""kincal_pin beside FIGAROH 1.0.2 on the same CSVs: held-out position error and in-process
calibration time of each, and their ratios, in one run.

FIGAROH runs in its own virtual environment (``benchmarks/peers/.venv-figaroh``, created here
with pip on first use: ``figaroh==1.0.2``, ``pin==4.1.0``), through ``figaroh_worker.py``: its
BaseCalibration as in its UR10 example (full_params, SE3 log-map residuals, its default
solve with outlier rejection), both frames unknown. kincal_pin: ``calibrate(params="full")``.
Both get the same URDF (kinematics only: visual and collision elements removed) and the same
CSV files; both are timed in-process around reading the CSVs and calibrating (FIGAROH:
constructor, initialize, solve, one fit per process; kincal_pin: read_csv and calibrate, the
leave-one-out fits back to back in this process), and scored the same way: RMS of the
position error norm [mm] on poses the fit never saw.

Data sets: the real UR10 camera data (23 poses, leave-one-out: 23 fits each), the real TALOS
left arm (61 poses; the last third by time held out), simulated UR10 (full model errors 1 mm /
0.1 deg, noise 50 um / 0.01 deg, 200 held-out poses) at 100 and 1000 poses (medians over
``--seeds`` data sets, with the count of fits that diverged: training RMS above 10x the noise
floor), and 10000 with ``--large``.

    python benchmarks/peers/bench_figaroh.py [--large] [--skip-talos]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

import numpy as np
from lxml import etree

import kincal_pin as kp

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
VENV = HERE / ".venv-figaroh"
REAL = ROOT / "tests" / "data" / "real"
NOISE = (50e-6, np.deg2rad(0.01))


def figaroh_python() -> Path:
    """FIGAROH's interpreter, its virtual environment created on first use."""
    py = VENV / "bin" / "python"
    if not py.exists():
        print(f"creating {VENV} (figaroh 1.0.2, pin 4.1.0) ...", file=sys.stderr, flush=True)
        venv.create(VENV, with_pip=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "figaroh==1.0.2", "pin==4.1.0"],
                       check=True)
    return py


def kinematic_urdf(xml: str, path: Path) -> Path:
    root = etree.fromstring(xml.encode())
    for tag in ("visual", "collision"):
        for e in list(root.iter(tag)):
            e.getparent().remove(e)
    path.write_bytes(etree.tostring(root))
    return path


def figaroh(job: dict, work: Path) -> dict:
    """One FIGAROH calibration (the worker's JSON line: seconds, position RMS)."""
    jf = work / f"job_{abs(hash(json.dumps(job, sort_keys=True)))}.json"
    job = {**job, "config_out": str(jf.with_suffix(".yaml"))}
    jf.write_text(json.dumps(job))
    out = subprocess.run([str(figaroh_python()), str(HERE / "figaroh_worker.py"), str(jf)],
                         capture_output=True, text=True, cwd=work)
    if out.returncode != 0:
        raise RuntimeError(f"FIGAROH failed on {job['train']}:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def kincal(robot, train_csv, val_csv, marker, joints) -> dict:
    """Read the CSVs and calibrate (timed together: FIGAROH's time includes its reading)."""
    t = time.perf_counter()
    train = kp.read_csv(train_csv, marker, joints)
    val = None if val_csv is None else kp.read_csv(val_csv, marker, joints)
    res = kp.calibrate(robot, train, params="full", validation=val)
    dt = time.perf_counter() - t
    m = res.metrics["calibrated"]
    out = {"seconds": dt, "train_position_rms_m": m.train["position_m"]["norm"]["rms"]}
    if val is not None:
        out["validation_position_rms_m"] = m.validation["position_m"]["norm"]["rms"]
    return out


def split_csv(src: Path, rows, dst: Path) -> Path:
    lines = src.read_text().splitlines()
    dst.write_text("\n".join([lines[0]] + [lines[1 + i] for i in rows]) + "\n")
    return dst


class Case:
    """One data set: a robot, its URDF for FIGAROH, and the job template."""

    def __init__(self, robot, work: Path, tool_link, ref_joint, orientation, marker_link):
        self.robot, self.work = robot, work
        self.urdf = kinematic_urdf(robot.urdf_xml, work / f"{robot.name}.urdf")
        self.marker = {1: marker_link}
        self.job = {"urdf": str(self.urdf), "joints": list(robot.joint_names),
                    "tool_link": tool_link, "ref_joint": ref_joint, "orientation": orientation}

    def both(self, train_csv: Path, val_csv: Path | None, n_train: int) -> tuple[dict, dict]:
        return self.ours(train_csv, val_csv), self.theirs(train_csv, val_csv, n_train)

    def ours(self, train_csv: Path, val_csv: Path | None) -> dict:
        return kincal(self.robot, train_csv, val_csv, self.marker, list(self.robot.joint_names))

    def theirs(self, train_csv: Path, val_csv: Path | None, n_train: int) -> dict:
        job = {**self.job, "train": str(train_csv), "n_train": n_train,
               "validation": None if val_csv is None else str(val_csv)}
        return figaroh(job, self.work)


def row(label, ours, theirs, note=""):
    key = "validation_position_rms_m"
    a, b = 1e3 * ours[key], 1e3 * theirs[key]
    print(f"{label:38s} {a:9.3f} {b:9.3f} {ours['seconds']:10.3f} {theirs['seconds']:10.3f} "
          f"{theirs['seconds'] / ours['seconds']:7.1f}x  {note}", flush=True)


def failed(r, noise=NOISE[0]):
    """A fit that ended far from the data: training RMS above 10x the noise floor."""
    return r["train_position_rms_m"] > 10 * np.sqrt(3) * noise


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--large", action="store_true", help="also simulated UR10 with 10000 poses")
    ap.add_argument("--skip-talos", action="store_true", help="leave out TALOS (FIGAROH ~1 min)")
    ap.add_argument("--seeds", type=int, default=5, help="simulated data sets per size (10000: 1)")
    a = ap.parse_args(argv)
    figaroh_python()
    with tempfile.TemporaryDirectory(prefix="kincal-peers-") as tmp:
        work = Path(tmp)
        print(f"{'data set':38s} {'held-out position RMS [mm]':>19s} {'calibration time [s]':>21s}")
        print(f"{'':38s} {'kincal':>9s} {'FIGAROH':>9s} {'kincal':>10s} {'FIGAROH':>10s} "
              f"{'ratio':>8s}")
        # UR10 camera, real: leave-one-out
        ur10 = kp.load_robot("ur10")
        case = Case(ur10, work, "wrist_3_link", "wrist_3_joint", True, "wrist_3_link")
        src = REAL / "ur10_camera" / "calibration.csv"
        n = len(src.read_text().splitlines()) - 1
        # kincal_pin's 23 fits back to back (a leave-one-out loop in one process), then
        # FIGAROH's: interleaved, each FIGAROH process in between left the next kincal_pin
        # fit ~1.5x slower (cold CPU caches), a cost of this harness, not of either tool
        splits = [(split_csv(src, [j for j in range(n) if j != i], work / f"loo_train_{i}.csv"),
                   split_csv(src, [i], work / f"loo_val_{i}.csv")) for i in range(n)]
        ours = [case.ours(tr, va) for tr, va in splits]
        res = [(o, case.theirs(tr, va, n - 1)) for o, (tr, va) in zip(ours, splits, strict=True)]

        def agg(side):
            rms = [r[side]["validation_position_rms_m"] for r in res]
            return {"validation_position_rms_m": float(np.sqrt(np.mean(np.square(rms)))),
                    "seconds": statistics.median(r[side]["seconds"] for r in res)}
        row(f"UR10 camera, real ({n}, leave-one-out)", agg(0), agg(1), f"times: median of {n} fits")
        # TALOS left arm, real: the last third by time held out
        if not a.skip_talos:
            src = REAL / "talos_left_arm" / "talos_left_arm_02_10_contact.csv"
            talos = kp.load_robot(str(REAL / "talos_left_arm" / "talos_full_v2.urdf"))
            t_col = np.loadtxt(src, delimiter=",", skiprows=1, usecols=0)
            order = np.argsort(t_col, kind="stable")
            cut = int(round(len(order) * 2 / 3))
            tcase = Case(talos, work, "gripper_left_base_link", "arm_left_7_joint", False,
                         "gripper_left_base_link")
            tcase.job["joints"] = ["torso_1_joint",
                                   "torso_2_joint"] + [f"arm_left_{k}_joint" for k in range(1, 8)]
            tr = split_csv(src, order[:cut], work / "talos_train.csv")
            va = split_csv(src, order[cut:], work / "talos_val.csv")
            ours, theirs = tcase.both(tr, va, cut)
            row(f"TALOS left arm, real ({cut} + {len(order) - cut} later)", ours, theirs)
        # simulated UR10
        sizes = [100, 1000] + ([10000] if a.large else [])
        for n in sizes:
            res = []
            seeds = range(a.seeds if n < 10000 else 1)
            for s in seeds:
                sim = kp.simulate(ur10, n, {1: "wrist_3_link"}, noise=NOISE, seed=1000 * s + n)
                val = kp.simulate(ur10, 200, {1: "wrist_3_link"}, noise=NOISE, errors=sim.truth,
                                  base=sim.base, marker_placements=sim.markers,
                                  seed=1000 * s + n + 1)
                tr, va = work / f"sim_{n}_{s}.csv", work / f"sim_{n}_{s}_val.csv"
                kp.write_csv(sim.measurements, tr)
                kp.write_csv(val.measurements, va)
                res.append(case.both(tr, va, n))
            def medians(side, res=res):  # (called in this iteration)
                return {k: statistics.median(r[side][k] for r in res)
                        for k in ("validation_position_rms_m", "seconds")}
            bad = [sum(failed(r[side]) for r in res) for side in (0, 1)]
            row(f"UR10 simulated ({n} + 200 held out)", medians(0), medians(1),
                f"medians of {len(res)} seeds; diverged: kincal {bad[0]}, FIGAROH {bad[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
