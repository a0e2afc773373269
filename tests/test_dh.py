"""DH / MDH conversion from URDF placements reproduces the kinematics exactly."""

import numpy as np
import pinocchio as pin
import pytest

from kincal_pin.parameters.dh import dh_transform
from kincal_pin.problem import make_blocks
from kincal_pin.simulate import simulate


def _dh_fk(block, q, beta=False):
    """World placement of the last DH frame from the DH table alone."""
    comp = block.comp
    G = block.G[0]
    for i, row in enumerate(block.table()):
        G = G * pin.SE3(pin.exp3(np.array([0, 0, q[i]])), np.zeros(3)) * dh_transform(row, comp)
    return G


@pytest.mark.parametrize("name,link",
                         [("ur10", "tool0"), ("panda", "panda_hand"), ("cmm3dof", "tip")])
def test_dh_table_reproduces_pinocchio(request, name, link):
    robot = request.getfixturevalue({"ur10": "ur10", "panda": "panda", "cmm3dof": "cmm"}[name])
    sim = simulate(robot, 3, {1: link}, seed=0)
    blk = make_blocks(robot, sim.measurements, "dh")[0]
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id(link)
    rng = np.random.default_rng(1)
    for _ in range(5):
        angles = rng.uniform(-2, 2, len(robot.joint_names))
        q = robot.configuration(angles)
        pin.framesForwardKinematics(model, data, q)
        chain_angles = [angles[robot.joint_names.index(model.names[j])] for j in blk.joint_ids]
        G = _dh_fk(blk, chain_angles)
        # the last DH frame is fixed to the measured link: same relative placement everywhere
        rel = (G.inverse() * data.oMf[fid]).homogeneous
        if _ == 0:
            rel0 = rel
        assert np.allclose(rel, rel0, atol=1e-9)



def test_cmm3dof_dh_parameters(cmm):
    """Seed 003's modified-DH table converted to standard DH keeps its link lengths."""
    sim = simulate(cmm, 3, {1: "tip"}, seed=0)
    blk = make_blocks(cmm, sim.measurements, "dh")[0]
    tab = blk.table()
    # link 2 -> 3 common normal is a2 = 0.31 m; last link to the tip 0.15 m
    assert np.isclose(abs(tab[1, 2]), 0.31, atol=1e-12)
    assert np.isclose(abs(tab[2, 2]), 0.15, atol=1e-12)


def test_mdh_beta_handles_parallel_axes(ur10):
    """UR10 joints 2-4 are parallel: DH cannot represent a tilt between them, MDH can."""
    sim = simulate(ur10, 60, {1: "tool0"}, seed=0, noise=(1e-12, 1e-12))
    from kincal_pin.fit import fit
    from kincal_pin.problem import Sigmas
    sig = Sigmas(1e-4, 1e-3, estimated=False)
    base, mk = sim.base, sim.markers
    dh = fit(ur10, sim.measurements, "dh", sig, base=base, markers=mk)
    mdh = fit(ur10, sim.measurements, "mdh", sig, base=base, markers=mk)
    r_dh = np.sqrt(np.mean(np.sum(dh.problem.errors(dh.x)[1][0] ** 2, axis=1)))
    r_mdh = np.sqrt(np.mean(np.sum(mdh.problem.errors(mdh.x)[1][0] ** 2, axis=1)))
    assert r_mdh < 1e-8 < 1e-5 < r_dh  # MDH is complete for this error; DH is not
    assert mdh.identifiability.rank == 30 and dh.identifiability.rank == 28
