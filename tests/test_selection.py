"""params="auto": cross-validation picks the model that predicts new poses best."""

import numpy as np

from kincal_pin.calibrate import calibrate
from kincal_pin.selection import folds
from kincal_pin.simulate import simulate


def test_folds_cover_every_pose_once():
    scheme, sets = folds(23, None)
    assert scheme == "leave-one-out" and len(sets) == 23
    scheme, sets = folds(100, None)
    assert scheme == "5-fold cross-validation"
    assert sorted(np.concatenate(sets).tolist()) == list(range(100))


def test_folds_are_disjoint_and_cross_validation_never_trains_on_held_out_rows(ur10, monkeypatch):
    for n, k in ((23, None), (100, None), (50, 7)):
        _, sets = folds(n, k)
        for i, a in enumerate(sets):
            for b in sets[:i]:
                assert not set(a) & set(b)
    import kincal_pin.fit as fit_module
    from kincal_pin.selection import cross_validate
    seen = []
    real_fit = fit_module.fit

    def spy(robot, meas, kind, *a, **kw):
        seen.append(set(meas.rows.tolist()))
        return real_fit(robot, meas, kind, *a, **kw)

    monkeypatch.setattr(fit_module, "fit", spy)
    sim = simulate(ur10, 40, {1: "tool0"}, seed=0)
    sel = cross_validate(ur10, sim.measurements, ["frames", "offsets"], kp_sigmas(), k=4)
    _, sets = folds(40, 4)
    held = [set(sim.measurements.rows[s].tolist()) for s in sets]
    # per fold: one frames-only fit (shared by the candidates), one offsets fit
    assert len(seen) == 4 * 2
    for rows in seen:
        assert sum(1 for h in held if not rows & h) == 1  # disjoint from exactly one held-out set
        assert len(rows) == 30
    assert sel.chosen in ("frames", "offsets")


def kp_sigmas():
    from kincal_pin.problem import Sigmas
    return Sigmas(50e-6, 1.7e-4, estimated=False)


def test_exact_geometry_small_noisy_data_chooses_frames(ur10):
    """Nothing to calibrate but the frames, few poses, 1 mm noise: a full model fits the
    training poses better and new poses worse; auto must notice and keep the frames."""
    sim = simulate(ur10, 20, {1: "tool0"}, errors={}, noise=(1e-3, np.deg2rad(0.1)), seed=1)
    val = simulate(ur10, 200, {1: "tool0"}, errors={}, base=sim.base,
                   marker_placements=sim.markers, noise=(1e-3, np.deg2rad(0.1)), seed=2)
    full = calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    m = full.metrics
    def rms(split):
        return split["position_m"]["norm"]["rms"]
    assert rms(m["calibrated"].train) < rms(m["frames"].train)
    assert rms(m["calibrated"].validation) > rms(m["frames"].validation)
    auto = calibrate(ur10, sim.measurements, params="auto", validation=val.measurements)
    assert auto.params == "frames"
    assert "<- chosen" in auto.report() and "leave-one-out" in auto.report()
    d = auto.to_dict()["selection"]
    assert d["chosen"] == "frames" and {c["kind"] for c in d["candidates"]} >= {"frames", "full",
                                                                                "offsets"}


def test_real_errors_choose_a_geometric_model(ur10):
    sim = simulate(ur10, 60, {1: "tool0"}, seed=3)
    res = calibrate(ur10, sim.measurements, params="auto")
    # the errors are drawn as the shrunk model's default prior says (1 mm / 0.1 deg): the
    # MAP estimate may predict best
    assert res.params in ("full", "mdh", "shrunk")
    scores = {s.kind: s for s in res.selection.scores}
    assert scores[res.params].position_rms_m < 0.2 * scores["frames"].position_rms_m


def test_shrunk_model_pulls_toward_nominal_where_full_overfits(ur10):
    """Exact geometry, 20 poses, 1 mm noise: full fits noise; the prior (1 mm, 0.1 deg) keeps
    the estimate near nominal, so held-out poses are predicted better, every parameter is
    estimated (none dropped) and fewer parameters are effectively fitted."""
    sim = simulate(ur10, 20, {1: "tool0"}, errors={}, noise=(1e-3, np.deg2rad(0.1)), seed=1)
    val = simulate(ur10, 200, {1: "tool0"}, errors={}, base=sim.base,
                   marker_placements=sim.markers, noise=(1e-3, np.deg2rad(0.1)), seed=2)
    v = lambda r: r.metrics["calibrated"].validation["position_m"]["norm"]["rms"]  # noqa: E731
    full = calibrate(ur10, sim.measurements, params="full", validation=val.measurements)
    shrunk = calibrate(ur10, sim.measurements, params="shrunk", validation=val.measurements)
    assert v(shrunk) < v(full)
    assert shrunk.identifiability.rank == len(shrunk.fit.problem.names)  # nothing dropped
    assert shrunk.fit.n_effective < full.fit.n_effective == full.identifiability.rank
    d = shrunk.to_dict()
    assert d["params"] == "shrunk"
    from kincal_pin.result_schema import check_result
    check_result(json_roundtrip(d))


def json_roundtrip(d):
    import json
    return json.loads(json.dumps(d))


def test_prior_rows_jacobian_matches_finite_differences(ur10):
    from kincal_pin.problem import build_problem
    sim = simulate(ur10, 8, {1: "tool0"}, seed=0)
    prob = build_problem(ur10, sim.measurements, "shrunk")
    x = np.random.default_rng(0).normal(0, 1e-3, prob.n)
    r, J = prob.residuals(x)
    assert len(r) == prob.n_measurement_residuals + prob.n_geometric
    eps = 1e-7
    for i in (0, 5, prob.n_geometric - 1, prob.n_geometric + 2):
        dx = np.zeros(prob.n)
        dx[i] = eps
        fd = (prob.residuals(x + dx, jacobian=False)[0]
              - prob.residuals(x - dx, jacobian=False)[0]) / (2 * eps)
        assert np.allclose(J[:, i], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_candidates_with_the_same_span_are_cross_validated_once(ur10):
    """On a UR10, mdh spans what full spans (dh does not: parallel axes); cross-validating
    both gives the same scores, so auto reuses full's and says so."""
    from kincal_pin.problem import Sigmas
    from kincal_pin.selection import cross_validate, same_span_as
    sim = simulate(ur10, 24, {1: "tool0"}, seed=4)
    sig = Sigmas(50e-6, np.deg2rad(0.01), estimated=False)
    twins = same_span_as(ur10, sim.measurements, ["frames", "offsets", "full", "dh", "mdh"], sig)
    assert set(twins) == {"mdh"} and twins["mdh"][0] == "full"
    both = cross_validate(ur10, sim.measurements, ["full", "mdh"], sig)
    a, b = both.scores
    assert abs(a.score - b.score) <= 1e-6 * a.score  # what the skip relies on
    res = calibrate(ur10, sim.measurements, params="auto", sigmas=sig)
    mdh = next(s for s in res.selection.scores if s.kind == "mdh")
    assert "same parameter span as full" in mdh.note and mdh.n_parameters == 42
    assert any("'mdh' spans the same parameter space as 'full'" in n for n in res.notes)


def test_acquisition_order_folds_are_contiguous_blocks():
    scheme, sets = folds(23, None, order="acquisition")
    assert "acquisition order" in scheme and len(sets) == 5
    assert np.array_equal(np.concatenate(sets), np.arange(23))
    assert all(np.array_equal(s, np.arange(s[0], s[-1] + 1)) for s in sets)


def test_one_standard_error_rule_chooses_the_simplest_model_near_the_best():
    """The report states both rules' choices; rule='1se' takes the candidate with the fewest
    effective parameters whose score is within one standard error of the best's."""
    import kincal_pin as kp
    robot = kp.load_robot("ur10")
    sim = kp.simulate(robot, 20, {1: "tool0"}, params="offsets", noise=(5e-5, 1e-4), seed=4)
    a = kp.calibrate(robot, sim.measurements)
    b = kp.calibrate(robot, sim.measurements, rule="1se")
    sel = b.selection
    best = next(s for s in sel.scores if s.kind == sel.best)
    near = [s for s in sel.scores if s.score is not None and s.score <= best.score + best.score_se]
    assert b.params == sel.one_se == min(near, key=lambda s: s.n_effective).kind
    assert a.selection.one_se == sel.one_se
    assert "one-standard-error rule (rule='1se') would choose" in a.report()
    assert "the one-standard-error rule: of the candidates" in b.report()


def test_scores_are_in_noise_units_not_the_frames_residuals(ur10):
    """fit.noise_sigmas (one linearized step of the full model) recovers the simulated noise
    of position and orientation, where the frames-only residuals mix in the geometric errors
    (and in another ratio): the model choice weighs position against orientation by it."""
    from kincal_pin.fit import estimate_sigmas, noise_sigmas
    from kincal_pin.problem import Sigmas
    noise = (50e-6, np.deg2rad(0.01))
    sim = simulate(ur10, 80, {1: "tool0"}, noise=noise, seed=5)
    frames = calibrate(ur10, sim.measurements, params="frames")
    fr = frames.fit
    raw = estimate_sigmas(fr.problem, fr.x, fr.identifiability.rank)
    got = noise_sigmas(ur10, sim.measurements, Sigmas(), fr.base_placement(),
                       fr.marker_placements())
    assert abs(got.position / noise[0] - 1) < 0.2 and abs(got.orientation / noise[1] - 1) < 0.2
    assert raw.position > 3 * noise[0]  # the frames-only residuals: geometry, not noise


def test_prior_width_search_passes_over_widths_no_fold_can_score(ur10, monkeypatch):
    """A width whose fold fits fail (on a closed-loop robot: a held-out pose where the loops
    do not close under a prior that lets the out-of-plane errors wander) does not end the
    search: the narrower widths are scored, and the note names the one passed over.
    (hybrid5dof's zoo cases: every width from x10 to x1 failed, and the shrunk model was
    never compared with full.) Here x3 and wider fail: from x1 the search widens to x3, which
    fails, and goes on narrower."""
    import kincal_pin.fit as fit_module
    from kincal_pin.errors import LoopNotClosed
    from kincal_pin.selection import cross_validate
    real_fit = fit_module.fit

    def too_wide_fails(robot, meas, kind, *a, prior=None, **kw):
        if kind == "shrunk" and prior is not None and prior[0] > 2e-3:
            raise LoopNotClosed(["stage1"], 1e-4, "at actuated [0.1]")
        return real_fit(robot, meas, kind, *a, prior=prior, **kw)

    monkeypatch.setattr(fit_module, "fit", too_wide_fails)
    sim = simulate(ur10, 40, {1: "tool0"}, seed=3)
    sel = cross_validate(ur10, sim.measurements, ["full", "shrunk"], kp_sigmas(), k=4)
    shrunk = next(s for s in sel.scores if s.kind == "shrunk")
    assert shrunk.score is not None
    assert sel.shrunk_prior[0] <= 1e-3 + 1e-12
    assert "not scored: x3 (" in shrunk.note and "stage1" in shrunk.note
    assert "x1 " in shrunk.note and "x0.3 " in shrunk.note  # scored on both sides
    assert "x10" not in shrunk.note  # (not tried past a width that failed)


def _sweep_inward(table, scales):
    """The search before: every width from the widest inward while the score improves."""
    tried = []
    for f in scales:
        s = table[f]
        if s is None:
            if tried:
                break
            continue
        tried.append((s, f))
        if len(tried) > 1 and s >= tried[-2][0]:
            break
    return min(tried)[1] if tried else None


def test_the_width_search_finds_the_inward_sweeps_width_with_fewer_widths():
    """Oracle: the sweep from the widest inward (the search before). On 2000 random score
    curves that fall and then rise with the width (the lowest anywhere, ties none), the
    search from x1 outward chooses the same width, scores at most one width more (a lowest
    at x10: x1, x3, x10 against x10, x3), fewer wherever the lowest is at x1 or narrower,
    and scores x10 (the costliest fits) only where x3 beats x1."""
    from kincal_pin.selection import PRIOR_SCALES, search_widths
    rng = np.random.default_rng(0)
    fewer = 0
    for _ in range(2000):
        low = rng.integers(len(PRIOR_SCALES))
        dist = np.abs(np.arange(len(PRIOR_SCALES)) - low)
        vals = np.cumsum(rng.uniform(0.1, 2.0, len(PRIOR_SCALES)))[dist] + rng.uniform(0, 0.05)
        table = dict(zip(PRIOR_SCALES, vals.tolist(), strict=True))
        seen = []

        def score_of(f, table=table, seen=seen):
            seen.append(f)
            return table[f]
        search_widths(score_of)
        chosen = min(seen, key=lambda f: table[f])
        assert chosen == _sweep_inward(table, PRIOR_SCALES), (table, seen)
        n_before = PRIOR_SCALES.index(chosen) + 1 + (chosen != PRIOR_SCALES[-1])
        assert len(seen) <= n_before + (chosen == 10.0)
        fewer += len(seen) < n_before
        assert (len(seen) < n_before) == (chosen <= 1.0), (table, seen)
        assert (10.0 in seen) == (table[3.0] < table[1.0])
    assert fewer > 500


def test_prior_width_follows_a_robot_built_tighter_than_the_base_prior(ur10):
    """Errors of 0.05 mm / 0.005 deg (a twentieth of the base prior): the folds go on past
    x1 to the narrower widths while the held-out score improves."""
    sim = simulate(ur10, 40, {1: "tool0"}, tolerance=(5e-5, np.deg2rad(0.005)),
                   noise=(50e-6, np.deg2rad(0.01)), seed=4)
    from kincal_pin.selection import cross_validate
    sel = cross_validate(ur10, sim.measurements, ["shrunk"], kp_sigmas(), k=4)
    shrunk = sel.scores[0]
    assert sel.shrunk_prior[0] < 1e-3, shrunk.note  # x0.3 or x0.1 of 1 mm
    assert "x0.3 " in shrunk.note
