"""Unidentifiable parameters are reported by name with the reason, and the solve goes on."""

import numpy as np

from kincal_pin.calibrate import calibrate
from kincal_pin.identifiability import analyze
from kincal_pin.simulate import simulate


def test_redundant_full_model_with_position_data(ur10):
    sim = simulate(ur10, 60, {1: "tool0"}, orientation=False, seed=4)
    res = calibrate(ur10, sim.measurements, params="full")
    ida = res.identifiability
    assert len(ida.names) == 45 and ida.rank == 27  # 4n + 6 - 3 for a 6R arm, positions only
    dropped = {d.name: d for d in ida.dropped}
    assert len(dropped) == 18
    # the first joint's placement duplicates the sensor-to-base transform
    d = dropped["shoulder_pan_joint.tz"]
    assert d.reason == "combined" and d.combined_with[0][0] == "base.tz"
    assert np.isclose(d.combined_with[0][1], 1.0, atol=1e-6)
    # the last joint's rotation about its own axis cannot be seen by a point on its axis
    text = res.report()
    assert "not identifiable: shoulder_pan_joint.tz: combined with base.tz" in text
    assert res.converged
    rows = {p["name"]: p for p in res.parameters()}
    assert rows["shoulder_pan_joint.tz"]["identifiable"] is False and rows["shoulder_pan_joint.tz"]["std"] is None
    assert res.metrics["calibrated"].train["position_m"]["norm"]["rms"] < 1e-4


def test_no_effect_is_named():
    J = np.array([[1.0, 0, 2.0], [0, 1.0, 0], [1.0, 1.0, 2.0]])
    ida = analyze(J, ["a.tx", "b.tx", "c.tx"], ["placement"] * 3)
    assert ida.rank == 2
    assert str(ida.dropped[0]) == "c.tx: combined with a.tx (+2)"
    J[:, 1] = 0
    ida = analyze(J, ["a.tx", "b.tx", "c.tx"], ["placement"] * 3)
    assert [str(d) for d in ida.dropped] == ["b.tx: no effect on these measurements",
                                            "c.tx: combined with a.tx (+2)"]


def test_frames_kept_before_geometry():
    J = np.array([[1.0, 1.0], [0, 0], [2.0, 2.0]])
    ida = analyze(J, ["joint.tx", "base.tx"], ["placement", "frames"])
    assert ida.free.tolist() == [False, True]


def test_project_maps_truth_to_base_values():
    J = np.array([[1.0, 0, 2.0], [0, 1.0, 0], [1.0, 1.0, 2.0]])
    ida = analyze(J, ["a", "b", "c"], ["placement"] * 3)
    x = np.array([0.1, 0.2, 0.3])
    p = ida.project(x)
    assert np.allclose(J @ p, J @ x) and p[2] == 0


def test_correlations_and_standard_errors_reported(ur10):
    sim = simulate(ur10, 40, {1: "tool0"}, seed=5)
    res = calibrate(ur10, sim.measurements, params="full")
    rows = [p for p in res.parameters() if p["identifiable"]]
    assert all(p["std"] > 0 for p in rows)
    for a, b, r in res.fit.correlations(0.0)[:3]:
        assert -1 <= r <= 1 and a != b


def test_two_markers_on_two_links(ur10):
    """Pose markers on the forearm and the tool: each marker's frame is estimated, the
    geometry between them too (36 identifiable = 30 + 6 for the second marker)."""
    sim = simulate(ur10, 60, {1: "tool0", 2: "forearm_link"}, seed=3)
    res = calibrate(ur10, sim.measurements, params="full")
    assert res.identifiability.rank == 36 and set(res.markers) == {1, 2}
    assert res.metrics["calibrated"].train["position_m"]["norm"]["rms"] < 2 * np.sqrt(3) * 50e-6
