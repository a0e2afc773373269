"""The library changes nothing beyond what it is asked to (issue 20, item 6): the allocator
is left alone unless asked, plots switch no matplotlib backend, two calibrations (or
sensitivity studies) in two threads share no counters or caches, and exporting a result
leaves the result as it was."""

import dataclasses
import os
import subprocess
import sys
import threading

import numpy as np
import pytest

import kincal_pin as kp

#: a child process that records every mallopt call made through ctypes, then runs a library
#: calibration ("lib") or the kincal command ("cli")
ALLOCATOR_CHILD = r"""
import ctypes, sys
calls = []
class Spy(ctypes.CDLL):
    def __getattr__(self, name):
        f = super().__getattr__(name)
        if name != "mallopt":
            return f
        def spy(*args):
            calls.append(args)
            return f(*args)
        return spy
ctypes.CDLL = Spy
import kincal_pin as kp
from kincal_pin import allocator
if sys.argv[1] == "lib":
    robot = kp.load_robot("cmm3dof")
    sim = kp.simulate(robot, 20, {1: "tip"}, orientation=False, seed=0)
    kp.calibrate(robot, sim.measurements, params="offsets")
else:
    from kincal_pin.cli import main
    assert main(["robots"]) == 0
print("RESULT", len(calls), allocator.applied())
"""


def _allocator_child(mode, tmp_path, **env):
    full = {k: v for k,
            v in os.environ.items() if k not in ("KINCAL_MALLOPT", "KINCAL_KEEP_MEMORY")}
    r = subprocess.run([sys.executable, "-P", "-c", ALLOCATOR_CHILD, mode], capture_output=True,
                       text=True, cwd=tmp_path, env={**full, **env})
    assert r.returncode == 0, r.stderr
    return r.stdout.split("RESULT")[-1].split()


def test_the_library_leaves_the_allocator_alone_unless_asked(tmp_path):
    assert _allocator_child("lib", tmp_path) == ["0", "None"]  # no mallopt at all
    assert _allocator_child("lib", tmp_path, KINCAL_MALLOPT="1") == ["2", "True"]  # glibc
    assert _allocator_child("cli", tmp_path) == ["2", "True"]  # the command keeps its setting
    assert _allocator_child("cli", tmp_path, KINCAL_MALLOPT="0") == ["0", "False"]
    assert _allocator_child("cli", tmp_path, KINCAL_KEEP_MEMORY="0") == ["0", "False"]


PLOTS_CHILD = r"""
import sys
import matplotlib
matplotlib.use("svg")  # the user's choice, which the plots must keep
import numpy as np
import kincal_pin as kp
from kincal_pin.planning import plan
from kincal_pin.sensitivity import sensitivity
from kincal_pin.view.report import write_report
out = sys.argv[1]
robot = kp.load_robot("cmm3dof")
sim = kp.simulate(robot, 25, {1: "tip"}, orientation=False, seed=0)
val = kp.simulate(robot, 15, {1: "tip"}, orientation=False, seed=1, errors=sim.truth,
                  base=sim.base, marker_placements=sim.markers)
res = kp.calibrate(robot, sim.measurements, params="offsets", validation=val.measurements)
write_report(res.to_dict(), out + "/r.html", markdown=out + "/md/r.md")  # PNG + SVG files
sensitivity(robot, "tip", params="offsets", samples=20, levels=2).plot(out + "/s.png")
plan(robot, 6, {1: "tip"}, params="offsets", candidates=60,
     orientation=False).plot_curve(out + "/c.png")
print("RESULT", "matplotlib.pyplot" in sys.modules, matplotlib.get_backend())
"""


def test_plots_switch_no_backend_and_leave_pyplot_alone(tmp_path):
    r = subprocess.run([sys.executable, "-P", "-c", PLOTS_CHILD, str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("RESULT")[-1].split() == ["False", "svg"]
    for f in ("r.html", "s.png", "c.png", "md/r_plots/convergence.png",
              "md/r_plots/per_pose_validation.svg"):
        assert (tmp_path / f).stat().st_size > 1000, f


def _in_threads(*jobs):
    """Run the jobs at the same time, one thread each; their results in order."""
    out, errors = [None] * len(jobs), []
    start = threading.Barrier(len(jobs))

    def run(k):
        try:
            start.wait()
            out[k] = jobs[k]()
        except BaseException as exc:  # noqa: BLE001 -- reported below
            errors.append(exc)
    threads = [threading.Thread(target=run, args=(k,)) for k in range(len(jobs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return out


def test_two_calibrations_in_two_threads_count_their_own_evaluations(ur10, cmm):
    from kincal_pin.counters import counting
    a = kp.simulate(ur10, 40, {1: "tool0"}, seed=0).measurements
    b = kp.simulate(cmm, 40, {1: "tip"}, orientation=False, seed=1).measurements

    def job(robot, meas):
        def go():
            with counting() as n:
                res = kp.calibrate(robot, meas, params="auto")
            return res.totals["residual_evaluations"], n.residual_evaluations
        return go
    alone = [job(ur10, a)(), job(cmm, b)()]
    assert alone[0][0] == alone[0][1] > 50 and alone[1][0] == alone[1][1] > 50
    assert alone[0][0] != alone[1][0]
    assert _in_threads(job(ur10, a), job(cmm, b)) == alone
    # nested counters both count; the old class attribute reads the calling thread's total
    from kincal_pin.problem import Problem
    before = Problem.evaluations
    with counting() as outer, counting() as inner:
        kp.calibrate(cmm, b, params="auto")
    assert outer.residual_evaluations == inner.residual_evaluations == alone[1][0]
    assert Problem.evaluations - before == alone[1][0]


def test_two_sensitivity_studies_in_two_threads_share_no_cache(ur10, cmm):
    from kincal_pin import parallel
    from kincal_pin import sensitivity as module
    from kincal_pin.sensitivity import sensitivity
    jobs = (lambda: sensitivity(ur10, "tool0", params="offsets", samples=40, levels=4, seed=1),
            lambda: sensitivity(cmm, "tip", params="dh", samples=40, levels=4, seed=2))
    alone = [j() for j in jobs]
    both = _in_threads(*jobs)
    for s, t in zip(alone, both, strict=True):
        assert np.array_equal(s.position, t.position) and s.reduced == t.reduced
    assert not hasattr(module, "_PROBLEMS") and not hasattr(parallel, "_ROBOTS")


def test_closed_loop_sampling_tells_its_caller_what_it_refused():
    from kincal_pin.simulate import sample_closed_configurations
    robot = kp.load_robot("hybrid5dof")
    refused = {}
    q = sample_closed_configurations(robot, 10, np.random.default_rng(0), refused=refused)
    assert len(q) == 10
    assert {"unreachable", "near-singular", "passive limits"} <= set(refused)
    assert all(isinstance(v, int) and v >= 0 for v in refused.values())
    assert not hasattr(sample_closed_configurations, "refused")  # no state left on the function


def test_export_returns_its_notes_and_leaves_the_result_alone(tmp_path, ur10):
    sim = kp.simulate(ur10, 30, {1: "wrist_3_joint"}, seed=3)
    res = kp.calibrate(ur10, sim.measurements, params="full")
    notes = list(res.notes)
    out = res.export_urdf(tmp_path / "c.urdf")
    assert res.notes == notes  # nothing appended to the result
    assert out.notes == ("marker 1: 'wrist_3_joint' is not a link; exported on the link that "
                         "carries it, 'wrist_3_link'",)
    assert out.path == tmp_path / "c.urdf" and os.fspath(out) == str(out) == str(out.path)
    assert "kincal_marker1" in out.path.read_text()
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.notes = ()


def test_planning_notes_what_it_left_out_in_the_plan_not_in_the_robot(tmp_path):
    from kincal_pin.planning import plan
    text = kp.load_robot("cmm3dof").urdf_xml.replace(
        '<link name="link1"/>',
        '<link name="link1"><collision><geometry><mesh filename="meshes/gone.stl"/></geometry>'
        '</collision></link>', 1)
    assert "gone.stl" in text
    (tmp_path / "r.urdf").write_text(text)
    robot = kp.load_robot(tmp_path / "r.urdf")
    before = list(robot.notes)
    p = plan(robot, 4, {1: "tip"}, params="offsets", candidates=40, orientation=False)
    assert robot.notes == before  # a later calibrate of this robot does not inherit the note
    assert p.notes == ["planning: 1 collision mesh(es) not found or outside the robot's "
                       "folders, left out of the self-collision check"]
    assert "note: planning: 1 collision mesh(es)" in p.summary()
    assert p.to_dict()["notes"] == p.notes
