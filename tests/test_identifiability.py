"""Unidentifiable parameters are reported by name with the reason, and the solve goes on."""

import numpy as np

import kincal_pin as kp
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
    tz = rows["shoulder_pan_joint.tz"]
    assert tz["identifiable"] is False and tz["std"] is None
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


def test_standard_errors_match_the_spread_of_repeated_calibrations(ur10):
    """The reported standard errors and correlations are what repeating the measurement
    would show: 30 noise draws on the same poses and truth, fitted with the given sigmas."""
    from kincal_pin.problem import Sigmas
    sim = simulate(ur10, 40, {1: "tool0"}, seed=5)
    sig = Sigmas(50e-6, np.deg2rad(0.01), estimated=False)
    first = calibrate(ur10, sim.measurements, params="full", sigmas=sig)
    free = first.fit.identifiability.free
    xs = []
    for seed in range(30):
        rep = simulate(ur10, 40, {1: "tool0"}, errors=sim.truth, base=sim.base,
                       marker_placements=sim.markers, q=sim.measurements.q, seed=100 + seed)
        r = calibrate(ur10, rep.measurements, params="full", sigmas=sig)
        assert np.array_equal(r.fit.identifiability.free, free)
        xs.append(r.fit.x[free])
    xs = np.array(xs)
    ratio = xs.std(axis=0, ddof=1) / first.fit.std[free]
    assert 0.75 < np.median(ratio) < 1.3, np.median(ratio)
    (a, b, rho), = first.fit.correlations(0.0)[:1]
    names = [n for n, f in zip(first.fit.problem.names, free, strict=False) if f]
    emp = np.corrcoef(xs[:, names.index(a)], xs[:, names.index(b)])[0, 1]
    assert abs(emp - rho) < 0.2, (a, b, rho, emp)


def test_two_markers_on_two_links(ur10):
    """Pose markers on the forearm and the tool: each marker's frame is estimated, the
    geometry between them too (36 identifiable = 30 + 6 for the second marker)."""
    sim = simulate(ur10, 60, {1: "tool0", 2: "forearm_link"}, seed=3)
    res = calibrate(ur10, sim.measurements, params="full")
    assert res.identifiability.rank == 36 and set(res.markers) == {1, 2}
    assert res.metrics["calibrated"].train["position_m"]["norm"]["rms"] < 2 * np.sqrt(3) * 50e-6


def test_known_frames_are_fixed_and_free_what_they_absorbed(ur10):
    """With the sensor-to-base and marker placements known (as seeds 003 and 004 calibrate),
    they are not estimated, and the first joint's placement — which the unknown base
    absorbs — becomes identifiable; recovery reaches the noise floor."""
    from kincal_pin.metrics import error_metrics
    from kincal_pin.problem import build_problem
    sim = simulate(ur10, 80, {1: "tool0"}, seed=2)
    val = simulate(ur10, 60, {1: "tool0"}, seed=3, errors=sim.truth, base=sim.base,
                   marker_placements=sim.markers)
    free_unknown = calibrate(ur10, sim.measurements, params="full").fit.identifiability
    res = calibrate(ur10, sim.measurements, params="full", validation=val.measurements,
                    known_base=sim.base, known_markers=sim.markers)
    names = res.fit.problem.names
    ida = res.identifiability
    assert not free_unknown.free[free_unknown.names.index("shoulder_pan_joint.tx")]
    assert ida.free[names.index("shoulder_pan_joint.tx")]
    assert not any(ida.free[i] for i, n in enumerate(names) if n.startswith(("base.", "marker1.")))
    assert np.allclose(res.base.homogeneous, sim.base.homogeneous)
    assert np.allclose(res.markers[1].homogeneous, sim.markers[1].homogeneous)
    x = np.random.default_rng(0).normal(0, 1e-3, len(names))
    px = ida.project(x)  # the base-parameter map covers the fixed frames too (zero there)
    assert px.shape == x.shape and not np.any(px[~ida.free])
    floor = error_metrics(build_problem(ur10, val.measurements, "full", base=sim.base,
                                        markers=sim.markers).errors(sim.x_true))
    got = res.metrics["calibrated"].validation
    assert got["position_m"]["norm"]["rms"] < 1.1 * floor["position_m"]["norm"]["rms"]
    auto = calibrate(ur10, sim.measurements, known_base=sim.base, known_markers=sim.markers)
    assert auto.params in ("full", "mdh", "shrunk")
    assert np.allclose(auto.base.homogeneous, sim.base.homogeneous)


def test_near_duplicates_that_pass_gram_schmidt_one_by_one_are_dropped():
    """Columns each 2e-6 apart from a kept one (as a description's rpy 1.5708 makes them)
    pass the Gram-Schmidt threshold one by one; together they leave a kept set of condition
    1e15. The conditioning test drops the later of each pair, reports its own share, and
    keeps a column that has 1e-3 of its own."""
    from kincal_pin.identifiability import UNIQUE
    rng = np.random.default_rng(0)
    base = rng.normal(size=(300, 6))
    near = base[:, :4] + 2e-6 * rng.normal(size=(300, 4))
    fine = base[:, 4:5] + 1e-3 * rng.normal(size=(300, 1))
    J = np.hstack([base, near, fine])
    names = [f"b{i}" for i in range(6)] + [f"n{i}" for i in range(4)] + ["f"]
    loose = analyze(J, names, ["placement"] * 11, unique=0.0)
    assert loose.rank == 11  # every column passes test 1 alone
    ida = analyze(J, names, ["placement"] * 11)
    assert ida.rank == 7 and ida.condition_number < 1e4
    assert [d.name for d in ida.dropped] == ["n0", "n1", "n2", "n3"]
    for d in ida.dropped:
        assert d.reason == "combined" and 1e-7 < d.unique < UNIQUE
        assert d.combined_with[0][0] == "b" + d.name[1] and abs(d.combined_with[0][1] - 1) < 1e-3
        assert "of its effect" in str(d)
    assert ida.free[names.index("f")]


def test_covariance_check_names_what_is_wrong():
    from kincal_pin.fit import check_covariance
    good = np.array([[4.0, 1.0], [1.0, 1.0]])
    assert check_covariance(good) == ""
    assert "not positive semi-definite" in check_covariance(np.array([[1.0, 2.0], [2.0, 1.0]]))
    assert "not symmetric" in check_covariance(np.array([[1.0, 0.5], [0.1, 1.0]]))
    assert "not positive" in check_covariance(np.array([[1.0, 0.0], [0.0, -1e-3]]))
    assert "non-finite" in check_covariance(np.array([[np.nan, 0.0], [0.0, 1.0]]))
    # round-off on a covariance near zero is no asymmetry: judged on the correlations
    # (correlations 1e-12 and 1.02e-12: 2 % apart element by element, 2e-14 as correlations)
    assert check_covariance(np.array([[1.0, 1e-18], [1.02e-18, 1e-12]])) == ""
    assert "not symmetric" in check_covariance(np.array([[1.0, 1e-3], [2e-3, 1.0]]))


def test_a_shrunk_fit_with_a_narrow_prior_has_standard_errors(cmm):
    """The shrunk model at 0.3 mm / 0.03 deg (what the folds choose for this data): its
    covariance passes the check, so the result has finite standard errors and the result
    file reads back (the elementwise symmetry test refused it: 1.8 % on a near-zero entry)."""
    sim = kp.simulate(cmm, 30, {1: "tip"}, orientation=False, seed=4)
    res = kp.calibrate(cmm, sim.measurements, params="shrunk", prior=(3e-4, np.deg2rad(0.03)))
    assert res.fit.covariance_problem == ""
    idx = np.flatnonzero(res.fit.identifiability.free)
    assert np.all(np.isfinite(res.fit.std[idx]))


def test_an_untrustworthy_covariance_is_reported_not_printed(ur10, tmp_path):
    """A result whose covariance fails the check prints the reason instead of standard
    errors and correlations, in the text, JSON (which still loads), HTML and Markdown."""
    import dataclasses

    from kincal_pin.fit import check_covariance
    from kincal_pin.result_schema import load_result
    from kincal_pin.view.report import write_report
    sim = kp.simulate(ur10, 30, {1: "tool0"}, seed=3)
    res = kp.calibrate(ur10, sim.measurements, params="full")
    assert res.fit.covariance_problem == "" and "±" in res.report()
    idx = np.flatnonzero(res.fit.identifiability.free)
    bad = res.fit.covariance.copy()
    a, b = idx[0], idx[1]
    bad[a, b] = bad[b, a] = 3 * np.sqrt(bad[a, a] * bad[b, b])  # |rho| = 3
    why = check_covariance(bad[np.ix_(idx, idx)])
    assert why
    broken = dataclasses.replace(res, fit=dataclasses.replace(res.fit, covariance=bad,
                                                              covariance_problem=why))
    text = broken.report()
    assert "no standard errors" in text and why in text and "±" not in text
    assert "strongly correlated" not in text
    d = broken.to_dict()
    assert d["uncertainty"] == {"ok": False, "problem": why} and d["correlations"] == []
    assert all(p["std"] is None for p in d["parameters"])
    path = broken.to_json(tmp_path / "r.json")
    loaded = load_result(path)
    html_path = tmp_path / "r.html"
    write_report(loaded, html_path, markdown=tmp_path / "r.md")
    assert "No standard errors" in html_path.read_text()
    assert "No standard errors" in (tmp_path / "r.md").read_text()
