#!/usr/bin/env python3
"""Big inputs, measured: reading 10⁶ CSV rows, ``--params frames`` on 10⁶ rows, ``full`` on
10⁵ rows (UR10, one pose marker, simulated). Each case runs in a fresh process, so its peak
memory (maximum resident set size, read as VmHWM: ru_maxrss would carry over this parent's)
is its own; wall times are printed beside the targets.

    python benchmarks/bench_inputs.py [--rows-read 1000000] [--rows-frames 1000000]
                                      [--rows-full 100000] [--keep DIR]

Targets (issue 7): read ≤ 5 s and ≤ 1 GB; frames ≤ 60 s; full ≤ 60 s and ≤ 2 GB.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = r"""
import json, resource, sys, time
import numpy as np
import kincal_pin as kp
from kincal_pin.measurements import read_csv
what, path, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
def peak_mb():
    # this process's own peak: VmHWM starts afresh at exec, while ru_maxrss keeps the
    # forking parent's resident size (1.1 GB after the parent simulated 10^6 poses)
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
robot = kp.load_robot("ur10")
base_rss = peak_mb()
out = {}
t = time.perf_counter()
meas = read_csv(path, {1: "tool0"}, robot.joint_names)
out["read_s"] = time.perf_counter() - t
if len(meas) > n:
    meas = meas.subset(np.arange(n))
if what != "read":
    t = time.perf_counter()
    res = kp.calibrate(robot, meas, params=what)
    out["calibrate_s"] = time.perf_counter() - t
    out["train_rms_mm"] = 1e3 * res.metrics["calibrated"].train["position_m"]["norm"]["rms"]
    out["nfev"] = res.fit.solution.nfev
out["rows"] = len(meas)
out["peak_rss_MB"] = peak_mb()
out["base_rss_MB"] = base_rss
print(json.dumps(out))
"""


def make_csv(path: Path, n: int) -> None:
    import kincal_pin as kp
    robot = kp.load_robot("ur10")
    t = time.perf_counter()
    sim = kp.simulate(robot, n, {1: "tool0"}, seed=0)
    kp.write_csv(sim.measurements, path, overwrite=True)
    print(f"[bench] simulated and wrote {n} poses to {path} ({path.stat().st_size / 1e6:.0f} MB) "
          f"in {time.perf_counter() - t:.1f} s", flush=True)


def run(what: str, path: Path, n: int) -> dict:
    r = subprocess.run([sys.executable, "-c", CHILD, what, str(path), str(n)],
                       capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{what} failed:\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows-read", type=int, default=1_000_000)
    ap.add_argument("--rows-frames", type=int, default=1_000_000)
    ap.add_argument("--rows-full", type=int, default=100_000)
    ap.add_argument("--keep", metavar="DIR", help="keep the generated CSVs there")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(a.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        big = folder / f"ur10_{max(a.rows_read, a.rows_frames)}.csv"
        small = folder / f"ur10_{a.rows_full}.csv"
        for p, n in ((big, max(a.rows_read, a.rows_frames)), (small, a.rows_full)):
            if not p.exists():
                make_csv(p, n)
        rows = []
        r = run("read", big, a.rows_read)
        rows.append(("read CSV", r["rows"], r["read_s"], r["peak_rss_MB"], "≤ 5 s, ≤ 1024 MB"))
        r = run("frames", big, a.rows_frames)
        rows.append(("calibrate --params frames", r["rows"], r["calibrate_s"], r["peak_rss_MB"],
                     "≤ 60 s"))
        r = run("full", small, a.rows_full)
        rows.append(("calibrate --params full", r["rows"], r["calibrate_s"], r["peak_rss_MB"],
                     "≤ 60 s, ≤ 2048 MB"))
    print(f"\n{'case':28s} {'rows':>9s} {'time [s]':>9s} {'peak RSS [MB]':>14s}  target")
    for name, n, t, mem, target in rows:
        print(f"{name:28s} {n:9d} {t:9.2f} {mem:14.0f}  {target}")
    print(f"(peak RSS includes the interpreter, Pinocchio and the UR10 model: "
          f"{r['base_rss_MB']:.0f} MB before reading)")


if __name__ == "__main__":
    main()
