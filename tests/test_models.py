"""Issue 20 item 4: the error models as one registry, the frozen options, the staged
pipeline; item 5: a fit is not "converged" with implausible corrections or a training cost
above the frames-only fit's."""

import argparse
import dataclasses
import json

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.cli import build_parser, main
from kincal_pin.measurements import from_arrays
from kincal_pin.parameters import models
from kincal_pin.parameters.joint_offsets import JointOffsets


def _toy(order: int, **kw) -> models.Model:
    """A model with the blocks of ``offsets`` under another name."""
    return models.Model("toy", order, serial=lambda robot, meas: [
        JointOffsets(robot.model, models._chain(robot, meas))], **kw)


def _params_choices(command: str) -> tuple:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    cmd = sub.choices[command]
    return tuple(next(a for a in cmd._actions if a.dest == "params").choices)


def test_the_registry_is_what_the_public_names_say():
    assert kp.CANDIDATES == models.names() == (
        "frames", "offsets", "physical", "full", "dh", "mdh", "compliant", "shrunk")
    from kincal_pin.problem import AUTO_CANDIDATES
    assert AUTO_CANDIDATES == models.names(auto=True)
    assert models.names(geometric=True) == ("offsets", "physical", "full", "dh", "mdh")
    assert _params_choices("calibrate") == ("auto", *models.names())
    for command in ("simulate", "sensitivity", "plan"):
        assert _params_choices(command) == models.names(geometric=True)


def test_a_registered_model_is_offered_everywhere(ur10, monkeypatch):
    """One entry: the command line's choices, auto's candidates, calibrate(params=...)."""
    assert "toy" not in _params_choices("calibrate")
    with pytest.raises(SystemExit):
        build_parser().parse_args(["calibrate", "ur10", "d.csv", "--params", "toy"])
    monkeypatch.setitem(models.MODELS, "toy", _toy(8, geometric=True,
                                                   description="offsets by another name"))
    assert "toy" in _params_choices("calibrate")
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    help_text = " ".join(sub.choices["calibrate"].format_help().split())
    assert "toy = offsets by another name" in help_text
    assert "toy" in _params_choices("simulate") and "toy" in _params_choices("plan")
    args = build_parser().parse_args(["calibrate", "ur10", "d.csv", "--params", "toy"])
    assert args.params == "toy"
    sim = kp.simulate(ur10, 20, {1: "tool0"}, seed=0)
    res = kp.calibrate(ur10, sim.measurements, params="toy")
    assert res.params == "toy" and len(res.parameters()) == 6 + 12
    auto = kp.calibrate(ur10, sim.measurements)
    assert "toy" in [s.kind for s in auto.selection.scores]
    monkeypatch.setitem(models.MODELS, "toy", _toy(8, auto=False))
    assert "toy" not in _params_choices("simulate")
    assert "toy" not in [s.kind for s in kp.calibrate(ur10, sim.measurements).selection.scores]


def test_ties_are_broken_by_the_registry_order(ur10, monkeypatch):
    """Two models with the same blocks score the same: the simpler in the registry wins."""
    from kincal_pin.selection import cross_validate
    sim = kp.simulate(ur10, 20, {1: "tool0"}, params="offsets", seed=1)
    sig = kp.Sigmas()
    for order, chosen in ((0, "toy"), (9, "offsets")):
        monkeypatch.setitem(models.MODELS, "toy", _toy(order))
        sel = cross_validate(ur10, sim.measurements, ["offsets", "toy"], sig)
        a, b = sel.scores
        assert a.score == pytest.approx(b.score, rel=1e-9)
        assert sel.chosen == chosen, (order, sel.table())
        assert ", ".join(models.names()) in sel.RULE


def test_an_unknown_model_lists_the_registry(ur10, monkeypatch):
    sim = kp.simulate(ur10, 10, {1: "tool0"}, seed=0)
    monkeypatch.setitem(models.MODELS, "toy", _toy(8))
    with pytest.raises(kp.ModelError, match="choose auto or one of frames, offsets, .*shrunk, toy"):
        kp.calibrate(ur10, sim.measurements, params="bogus")
    from kincal_pin.problem import make_blocks
    with pytest.raises(kp.ModelError, match="unknown error model 'bogus'; .*, toy"):
        make_blocks(ur10, sim.measurements, "bogus")


def test_support_comes_from_the_builders(ur10):
    """A model without a serial builder is refused on a serial robot with its own reason."""
    sim = kp.simulate(ur10, 10, {1: "tool0"}, seed=0)
    with pytest.raises(kp.ModelError, match="the 'physical' model is the declared"):
        models.get("physical").blocks(ur10, sim.measurements)
    assert not models.get("physical").offered_for(ur10)
    assert models.get("compliant").closed_loop is None and models.get("dh").closed_loop is None


def test_the_options_are_frozen(ur10):
    from kincal_pin.options import CalibrationOptions, FitOptions
    sim = kp.simulate(ur10, 10, {1: "tool0"}, seed=0)
    o = FitOptions(ur10, sim.measurements, kp.Sigmas(), markers={1: sim.markers[1]})
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.loss = "huber"
    with pytest.raises(TypeError):
        o.markers[2] = sim.markers[1]
    h = o.but(loss="huber")
    assert (h.loss, o.loss) == ("huber", "linear") and h.markers is o.markers
    c = CalibrationOptions(params="full", sigmas=(1e-4, 1e-3), solver_options={"seed": 1})
    assert c.user_sigmas and not c.sigmas.estimated
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.params = "dh"
    with pytest.raises(TypeError):
        c.solver_options["seed"] = 2
    with pytest.raises(kp.ModelError, match="unknown params 'nope'"):
        CalibrationOptions(params="nope")


def _wrong_link(ur10):
    """UR10 pose data of tool0 given as measured on wrist_2_link: the full model bends the
    arm by degrees to fit them."""
    m = kp.simulate(ur10, 30, {1: "tool0"}, seed=4).measurements
    spec = {"frame": "wrist_2_link", "position": m.markers[0].position,
            "rotation": m.markers[0].rotation}
    return from_arrays(m.joint_names, m.q, {1: spec})


def test_implausible_corrections_are_not_converged(ur10, tmp_path, capsys):
    res = kp.calibrate(ur10, _wrong_link(ur10), params="full")
    assert "implausible_correction" in {d.code for d in res.diagnostics}
    assert not res.converged and not res.fit.solution.converged
    msg = res.fit.solution.message
    assert msg.startswith("not converged: ") and "beyond the plausible range" in msg
    assert "(the solver: " in msg  # what the solver said is kept
    assert (f"solver: NOT converged (final fit: {res.fit.solution.nfev} evaluations): {msg}"
            in res.report())
    d = res.to_dict()["solver"]
    assert d["converged"] is False and d["message"] == msg
    nc = next(x for x in res.diagnostics if x.code == "not_converged")
    assert nc.message == f"the final fit is {msg}"
    # a wider plausible range: the same fit is converged
    wide = kp.calibrate(ur10, _wrong_link(ur10), params="full", plausible=(1.0, np.pi))
    assert wide.converged and not wide.fit.solution.message.startswith("not converged")
    # the command line prints and writes the same verdict
    csv, out = tmp_path / "t.csv", tmp_path / "r.json"
    kp.write_csv(_wrong_link(ur10), csv)
    assert main(["calibrate", "ur10", str(csv), "--marker", "1=wrist_2_link", "--params", "full",
                 "--json", str(out), "--quiet"]) == 0
    assert "not converged: " in capsys.readouterr().out
    assert json.loads(out.read_text())["solver"]["converged"] is False


def test_a_training_cost_above_the_frames_only_fit_is_not_converged(ur10):
    """A global optimizer's own answer after one generation of four, without LM and without
    the start among its individuals (pymoo's own sampling): worse than the nominal geometry
    with the fitted frames, which is this problem at x = 0."""
    sim = kp.simulate(ur10, 30, {1: "tool0"}, seed=4)
    res = kp.calibrate(ur10, sim.measurements, params="full", solver="ga",
                       solver_options={"population": 4, "generations": 1, "refine": False,
                                       "seed": 1, "include_start": False})
    assert not res.converged
    msg = res.fit.solution.message
    assert msg.startswith("not converged: ") and "ends above the frames-only fit's" in msg
    r0 = res.fit.problem.residuals(np.zeros(res.fit.problem.n))[0]  # the frames-only fit
    assert res.fit.solution.cost > 0.5 * r0 @ r0
    # refined by LM, the same search ends below the frames-only fit: converged
    ok = kp.calibrate(ur10, sim.measurements, params="full", solver="ga",
                      solver_options={"population": 4, "generations": 1, "seed": 1})
    assert ok.converged, ok.fit.solution.message


def test_the_verdict_rule(ur10):
    """``diagnostics.verdict`` directly: its two conditions, and ``objective`` is scipy's."""
    from scipy.optimize import least_squares

    from kincal_pin.diagnostics import objective, verdict
    sim = kp.simulate(ur10, 30, {1: "tool0"}, seed=4)
    res = kp.calibrate(ur10, sim.measurements, params="full")
    cost = objective(res.fit.solution.residuals)
    assert cost == pytest.approx(res.fit.solution.cost, rel=1e-12)
    assert verdict(res.fit, cost * 1.01) is None
    assert verdict(res.fit, None) is None
    assert "ends above the frames-only fit's" in verdict(res.fit, cost * 0.99)
    tight = verdict(res.fit, None, plausible=(1e-7, 1e-7))
    assert "beyond the plausible range (0.0001 mm" in tight
    both = verdict(res.fit, cost * 0.5, plausible=(1e-7, 1e-7))
    assert "plausible range" in both and "frames-only" in both
    rng = np.random.default_rng(0)
    for loss in ("linear", "huber", "soft_l1"):
        y = rng.standard_normal(40) * 4
        sol = least_squares(lambda x, y=y: y - x, np.zeros(40) + 0.3, loss=loss, f_scale=3.0,
                            max_nfev=1)
        assert objective(sol.fun, loss, 3.0) == pytest.approx(sol.cost, rel=1e-12), loss


def test_calibrate_keeps_its_keywords():
    """The pipeline behind it changed; the public signature did not (issue 21 added the
    parameter subset's two keywords at the end: every former call means the same)."""
    import inspect
    assert list(inspect.signature(kp.calibrate).parameters) == [
        "robot", "measurements", "params", "validation", "sigmas", "loss", "folds", "base",
        "markers", "verbose", "plausible", "prior", "known_base", "known_markers", "cv_order",
        "residual", "solver", "solver_options", "rule", "blas_threads", "only", "exclude"]


def test_the_readme_documents_every_registered_model():
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for name in models.names():
        assert f"| `{name}` |" in readme, name
    assert "--params auto|" + "|".join(models.names()) in readme
