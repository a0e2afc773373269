"""One-at-a-time Monte Carlo sensitivity (seed 002 section 3, eq. 37): the paper's method
("normal") and the earlier reading kept by name ("uniform-levels")."""

import json

import numpy as np
import pinocchio as pin
import pytest

import kincal_pin as kp
from kincal_pin.cli import main
from kincal_pin.sensitivity import sensitivity


def _lever_arms(robot, q, link):
    """The largest distance of ``link``'s origin from each joint's axis over the
    configurations ``q`` (plain Pinocchio)."""
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id(link)
    arms = np.zeros(model.njoints - 1)
    for qi in q:
        pin.framesForwardKinematics(model, data, qi)
        p = data.oMf[fid].translation
        for k, j in enumerate(range(1, model.njoints)):
            M = data.oMi[j]
            axis = M.rotation[:, 2]
            d = p - M.translation
            arms[k] = max(arms[k], np.linalg.norm(d - axis * (axis @ d)))
    return arms


def test_seed002_index_of_a_serial_arm_equals_the_hand_computed_one():
    """cmm3dof, joint zeros, the paper's method: an error e of joint k's zero rotates the
    tip about that joint's axis, by 2 d sin(|e|/2) [m] at distance d from the axis and by
    |e| [rad]; eq. 37's index with w_p = 2/mm, w_o = 0.5/deg is then the largest of
    2 (1000 * 2 d_max sin(|e|/2)) + 0.5 deg(|e|) over the draws, |e| the largest of the
    M draws of N(0, (0.1 deg / 6)^2) (the task's stream: default_rng([seed, k])), d_max the
    largest lever arm over the N poses (drawn from default_rng(seed)). The draws' largest
    lies between 2.5 and 4.5 sigma for M = 300 (a normal's tail), independently of the stream."""
    robot = kp.load_robot("cmm3dof")
    M, N, seed, tol = 300, 7, 4, np.deg2rad(0.1)
    s = sensitivity(robot, "tip", params="offsets", samples=M, poses=N, weights=(2.0, 0.5),
                    seed=seed)
    assert s.method == "normal" and s.poses == N and s.samples == M
    from kincal_pin.simulate import sample_configurations
    arms = _lever_arms(robot, sample_configurations(robot, N, np.random.default_rng(seed)), "tip")
    for k in range(3):
        e = np.abs(np.random.default_rng([seed, k]).normal(0, tol / 6, M)).max()
        assert 2.5 * tol / 6 < e < 4.5 * tol / 6
        by_hand = 2.0 * 1e3 * 2 * arms[k] * np.sin(e / 2) + 0.5 * np.rad2deg(e)
        assert s.index[k] == pytest.approx(by_hand, rel=1e-7)
        assert s.position[k] == pytest.approx(2 * arms[k] * np.sin(e / 2), rel=1e-7)
        assert s.orientation[k] == pytest.approx(e, rel=1e-7)
    assert list(s.order) == list(np.argsort(-s.index))


def test_seed002_joint_space_index_of_a_motor_zero_is_the_largest_draw():
    """hybrid5dof, joint-space variant (platform angles imposed, wrist motors predicted): a
    zero offset e of wrist motor a shifts its predicted reading by e and nothing else, so its
    index is max |e| over the M draws of N(0, (0.2 deg / 6)^2); the main arm's joint zero
    theta1 does not enter the wrist's joint space at all (index 0)."""
    robot = kp.load_robot("hybrid5dof")
    M, seed = 40, 2
    s = sensitivity(robot, joint_space={"measured": ["wrist_beta", "wrist_gamma"],
                                        "predicted": ["wrist_a_motor", "wrist_b_motor"]},
                    select=["wrist_a.q0", "main.theta1", "wrist_a_stage3.l_t"], samples=M,
                    poses=3, seed=seed)
    assert sorted(s.names) == ["main.theta1", "wrist_a.q0", "wrist_a_stage3.l_t"]
    from kincal_pin.loops.joint_space import JointSpaceProblem
    names = JointSpaceProblem(robot, np.zeros((1, 5)), {"wrist_beta": [0.0], "wrist_gamma": [0.0]},
                              ["wrist_a_motor", "wrist_b_motor"], 1.0).names
    e = np.abs(np.random.default_rng([seed, names.index("wrist_a.q0")])
               .normal(0, np.deg2rad(0.2) / 6, M)).max()
    K = dict(zip(s.names, s.joint, strict=True))
    assert K["wrist_a.q0"] == pytest.approx(e, rel=1e-6)
    assert K["main.theta1"] < 1e-9 and K["wrist_a_stage3.l_t"] > 1e-6
    assert s.index_unit.startswith("rad") and np.array_equal(s.index, s.joint)


def test_sensitivity_of_a_serial_arm_matches_hand_computed_lever_arms():
    """The earlier reading, kept by name (method="uniform-levels"): cmm3dof, an error e of a
    joint zero moves the tip by |e| times the distance from that joint's axis; the largest
    over the draws approaches tolerance x the largest lever arm over the configurations
    (hand computation with plain Pinocchio)."""
    robot = kp.load_robot("cmm3dof")
    s = sensitivity(robot, "tip", params="offsets", samples=400, levels=20, seed=1,
                    method="uniform-levels")
    assert s.names == [f"{j}.offset" for j in robot.joint_names]
    assert np.allclose(s.tolerances, np.deg2rad(0.1))
    from kincal_pin.simulate import sample_configurations
    arms = _lever_arms(robot, sample_configurations(robot, 20, np.random.default_rng(1)), "tip")
    bound = np.deg2rad(0.1) * arms
    assert np.all(s.position <= bound * (1 + 1e-6))
    assert np.all(s.position >= 0.8 * bound)  # 20 error levels reach close to the bound
    assert list(s.order) == list(np.argsort(-arms))


def test_sensitivity_of_hybrid5dof_ranks_its_table_2(tmp_path):
    png, js = tmp_path / "s.png", tmp_path / "s.json"
    assert main(["sensitivity", "hybrid5dof", "--marker", "tool", "-M", "12", "-N", "5",
                 "--png", str(png), "--json", str(js), "--quiet"]) == 0
    d = json.loads(js.read_text())
    assert len(d["parameters"]) == 36 and png.stat().st_size > 1000
    ranks = {p["name"]: p for p in d["parameters"]}
    # a joint zero of the main arm moves the tool far more than the wrist's leg lengths
    assert ranks["main.theta1"]["rank"] < ranks["wrist_a.s"]["rank"]
    assert "main.theta1" in d["reduced"] and "wrist.r_platform" not in d["reduced"]
    assert all(p["max_position_error_m"] > 0 for p in d["parameters"])


def test_sensitivity_in_the_local_pool_and_on_a_dask_scheduler_equals_the_serial_run():
    """The local default (a pool of processes) and an existing Dask scheduler by its address
    (here a small cluster on 127.0.0.1) give the serial run's numbers exactly."""
    from dask.distributed import LocalCluster
    robot = kp.load_robot("cmm3dof")
    kw = dict(params="dh", samples=60, levels=6, seed=3, method="uniform-levels")
    serial = sensitivity(robot, "tip", **kw)
    pooled = sensitivity(robot, "tip", scheduler="local", workers=2, **kw)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                      host="127.0.0.1", dashboard_address="127.0.0.1:0") as cluster:
        dask = sensitivity(robot, "tip", scheduler=cluster.scheduler_address, **kw)
    for other in (pooled, dask):
        assert np.array_equal(serial.position, other.position)
        assert np.array_equal(serial.orientation, other.orientation)
        assert serial.reduced == other.reduced


def test_closed_loop_sensitivity_in_the_pool_is_identical_too():
    """Each task closes its loops from the nominal closure, whatever ran before it on its
    worker: bit-identical to the serial run."""
    robot = kp.load_robot("hybrid5dof")
    kw = dict(samples=3, poses=3, seed=5)
    serial = sensitivity(robot, "tool", **kw)
    pooled = sensitivity(robot, "tool", scheduler=None, workers=2, **kw)
    assert np.array_equal(serial.position, pooled.position)
    assert np.array_equal(serial.index, pooled.index)
    js = dict(joint_space={"measured": ["wrist_beta", "wrist_gamma"],
                           "predicted": ["wrist_a_motor", "wrist_b_motor"]}, select=["wrist_a*"])
    serial = sensitivity(robot, **js, **kw)
    pooled = sensitivity(robot, scheduler=None, workers=2, **js, **kw)
    assert np.array_equal(serial.joint, pooled.joint)


def test_sensitivity_defaults_and_bad_links(capsys):
    """A serial robot declares nothing: full by default; an unknown link is named at once."""
    assert main(["sensitivity", "cmm3dof", "--marker", "tip", "-M", "20", "--quiet"]) == 0
    assert "(full model" in capsys.readouterr().out
    assert main(["sensitivity", "cmm3dof", "--marker", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "nosuch" in err and err.count("kincal: error:") == 1
    for argv, word in ((["--select", "nosuch*"], "nosuch*"), ([], "--marker"),
                       (["--measured", "joint1"], "--predicted")):
        base = ["sensitivity", "cmm3dof", "-M", "2", "-N", "2", "--quiet"]
        if word != "--marker" and word != "--predicted":
            base += ["--marker", "tip"]
        assert main(base + argv) == 2
        err = capsys.readouterr().err
        assert word in err and err.count("kincal: error:") == 1, (argv, err)
    base = ["sensitivity", "hybrid5dof", "-M", "2", "-N", "2", "--quiet"]
    for argv, word in ((["--measured", "nosuch", "--predicted", "wrist_a_motor"], "nosuch"),
                       (["--measured", "wrist_beta", "--predicted", "wrist_beta"], "not actuated"),
                       (["--measured", "wrist_beta,wrist_gamma", "--predicted", "wrist_a_motor"],
                        "as many")):
        assert main(base + argv) == 2
        err = capsys.readouterr().err
        assert word in err and err.count("kincal: error:") == 1, (argv, err)


def _listening(_):
    """The addresses this process listens on, and its process id."""
    import os

    import psutil
    return os.getpid(), sorted({s.laddr.ip for s in psutil.Process().net_connections(kind="inet")
                                if s.status == "LISTEN"})


def test_the_local_pool_runs_in_other_processes_and_opens_no_port():
    """The local default is a pool of worker processes (not this one) that listen nowhere:
    no scheduler, no nannies, no dashboard."""
    import os

    from kincal_pin.parallel import run_tasks
    seen = run_tasks(_listening, range(4), scheduler="local", workers=2)
    assert all(ips == [] for _, ips in seen), seen
    assert os.getpid() not in {pid for pid, _ in seen} and len({pid for pid, _ in seen}) <= 2


def test_a_scheduler_address_without_the_dask_extra_is_one_clear_error(monkeypatch):
    """Dask is an extra: a tcp:// scheduler without it says how to install it, before any
    work; serial and local need no Dask at all."""
    import sys

    from kincal_pin.errors import KincalError
    from kincal_pin.parallel import run_tasks
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if missing
    monkeypatch.setitem(sys.modules, "dask", None)
    with pytest.raises(KincalError, match=r"Dask is not installed; install the extra with "
                                          r"pip install 'kincal_pin\[dask\]'"):
        run_tasks(abs, [-1, -2], scheduler="tcp://127.0.0.1:8786")
    assert run_tasks(abs, [-1, -2, -3], scheduler="local", workers=2) == [1, 2, 3]


def test_serial_tasks_report_progress_like_the_cluster():
    from kincal_pin.parallel import run_tasks
    said = []
    out = run_tasks(lambda v: v * v, range(20), scheduler="serial", progress=said.append)
    assert out == [v * v for v in range(20)]
    assert said[0] == "2 of 20 tasks done" and said[-1] == "20 of 20 tasks done" and len(said) == 10
