"""calibrate(): the main job, from a robot and measurements to a CalibrationResult."""

from __future__ import annotations

import contextlib
import functools
import sys
import time
import warnings

import numpy as np
import pinocchio as pin

from .diagnostics import PLAUSIBLE
from .diagnostics import check as check_diagnostics
from .errors import InvalidArgument, KincalError, ModelError, NotEnoughData
from .fit import Fit, estimate_sigmas, fit, noise_sigmas, reweighted
from .measurements.dataset import Measurements
from .metrics import error_metrics, per_pose_errors
from .problem import AUTO_CANDIDATES, CANDIDATES, Sigmas, build_problem
from .result import CalibrationResult, ModelMetrics
from .robot import Robot, load_robot
from .selection import Selection, cross_validate, same_span_as
from .solvers.frames_init import initial_frames


def _progress_printer(enabled: bool):
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        if enabled:
            print(f"[kincal {time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)
    return say


def _usable_candidates(robot: Robot, meas: Measurements, notes: list) -> list[str]:
    from .problem import make_blocks

    out = []
    for kind in AUTO_CANDIDATES:
        if kind == "physical" and not (robot.loops and robot.loops.parameters):
            continue  # nothing declared: not a candidate, nothing to say
        try:
            make_blocks(robot, meas, kind)
        except ModelError as exc:
            notes.append(f"candidate {kind!r} skipped: {exc}")
            continue
        out.append(kind)
    return out


def _score_units(robot, meas, cands, sig, frames_fit, known) -> Sigmas:
    """Noise sigmas for the model choice's scores (``fit.noise_sigmas``: one linearized step
    of the richest geometric candidate), or the frames-only ones when it cannot be built."""
    richest = next((k for k in ("full", "physical", "offsets") if k in cands), None)
    if richest is None:
        return sig
    try:
        return noise_sigmas(robot, meas, sig, frames_fit.base_placement(),
                            frames_fit.marker_placements(), known, kind=richest)
    except KincalError:
        return sig


def _metrics(prob, x, validation, robot, kind, sigmas, held: dict | None = None):
    """Figures of ``prob`` at ``x`` on its poses and on ``validation``; ``held`` keeps the
    validation problems by model and frames (the nominal and frames-only models share one)."""
    train = prob.errors(x)
    out = ModelMetrics(kind=kind, train=error_metrics(train), train_per_pose=per_pose_errors(train))
    if validation is not None:
        key = (prob.kind, prob.base.reference.homogeneous.tobytes(),
               tuple((k, b.reference.homogeneous.tobytes()) for k, b in prob.markers.items()),
               tuple((k, v.tobytes()) for k, v in prob.target_references.items()))
        held = {} if held is None else held
        if key not in held:
            held[key] = build_problem(robot, validation, prob.kind, sigmas,
                                      base=prob.base.reference,
                                      markers={k: b.reference for k, b in prob.markers.items()},
                                      targets=prob.target_references)
        vp = held[key]
        val = vp.errors(x)
        out.validation = error_metrics(val)
        out.validation_per_pose = per_pose_errors(val)
    return out


def calibrate(robot: Robot | str, measurements: Measurements, params: str = "auto",
              validation: Measurements | None = None,
              sigmas: Sigmas | tuple[float, float] | None = None, loss: str = "linear",
              folds: int | None = None, base: pin.SE3 | None = None,
              markers: dict | None = None, verbose: bool = False,
              plausible: tuple[float, float] = PLAUSIBLE,
              prior: tuple[float, float] | None = None,
              known_base: pin.SE3 | None = None, known_markers: dict | None = None,
              cv_order: str = "auto", residual: str = "auto", solver: str = "lm",
              solver_options: dict | None = None, rule: str = "1%",
              blas_threads: int | None = 1) -> CalibrationResult:
    """Identify the robot's geometric errors from measurements.

    Args:
        robot: a Robot, or anything ``load_robot`` accepts.
        measurements: training measurements (``read_csv`` or ``from_arrays``).
        params: "auto" (cross-validated choice among frames, offsets, full, dh, mdh), or one
            of those names, or "shrunk" (full with a Gaussian prior toward nominal, ``prior``).
        validation: held-out measurements for the report (never used to fit).
        sigmas: measurement noise (position [m], orientation [rad]) used as weights; default
            estimated from the residuals (two passes), starting from (1 mm, 0.01 rad).
        loss: "linear", or a robust "huber" / "soft_l1" (threshold 3 sigma).
        folds: k of k-fold cross-validation for params="auto"; default leave-one-out up to
            30 poses, 5-fold beyond.
        base, markers: known sensor-to-base and marker placements to start from (default:
            closed-form estimates).
        verbose: print progress to stderr.
        plausible: corrections beyond (length [m], angle [rad]) are flagged in the
            diagnostics (``result.diagnostics``); default (20 mm, 2 deg).
        prior: standard deviations (length [m], angle [rad]) of the ``shrunk`` model's
            Gaussian prior on the geometric errors; default (1 mm, 0.1 deg). With
            params="auto" the base of the widths tried (x10, x3, x1, chosen by the folds).
        cv_order: folds of the model choice: "random", "acquisition" (contiguous blocks in
            row order, later poses held out) or "auto" (acquisition when the CSV has a time
            column such as ``t``).
        known_base, known_markers: frames known from elsewhere (robot base in the sensor
            frame; {k: marker placement on its link}): fixed, never estimated, and the
            identifiability analysis keeps the geometric parameters they would have absorbed.
        residual: what the final fit minimizes: "pose" (measured minus predicted marker poses,
            every loop closed per pose), "ik" (a platform on PUS legs: the actuator values the
            closed-form inverse kinematics predicts from each measured pose minus the
            readings [m]; no loop solve; params frames, offsets or physical) or "auto" (ik
            where it applies to an explicitly chosen model, pose otherwise). The frames-only
            start, the model choice and every reported figure are in pose space either way.
        blas_threads: threads of the BLAS pool (OpenBLAS, MKL) during the job, through
            threadpoolctl; default 1: the products are small (tens of columns), and a machine
            under load slows a threaded pool 2-3x (benchmarks/bench_threads.py). None leaves
            the pool as it is.
        rule: model choice of params="auto": "1%" (lowest held-out score; within 1 % a tie,
            the fewest identifiable parameters win) or "1se" (the one-standard-error rule: the
            simplest model whose score is within one standard error of the best's). The
            report states the other rule's choice too.
        solver: "lm" (Levenberg-Marquardt from the nominal model) or a global optimizer for
            the final fit: "ga", "pso", "qpso", "sapso", "de" (``solvers/global_opt.py``),
            searching within the parameters' tolerances; ``solver_options``: population
            (40), generations (100), seed (0), spread (3: tolerances searched), refine (True:
            polish the best point by LM). Model choice and the weight re-estimation use LM.
    """
    if blas_threads is not None:  # the whole job with a limited BLAS pool
        kw = {k: v for k, v in locals().items() if k != "blas_threads"}
        with _blas_pools().limit(limits=blas_threads):
            return calibrate(**kw, blas_threads=None)
    say = _progress_printer(verbose)
    from .solvers.global_opt import SOLVERS
    if solver not in SOLVERS:
        raise InvalidArgument(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}")
    if prior is not None:
        from .problem import check_prior
        prior = check_prior(prior)
    if residual == "ik" and params == "auto":
        raise ModelError("residual='ik' fits one model: choose params frames, offsets or "
                         "physical (the model choice of params='auto' is in pose space)")
    from .problem import Problem
    evals0, t0 = Problem.evaluations, time.perf_counter()
    if not isinstance(robot, Robot):
        robot = load_robot(robot)
    notes = list(robot.notes) + list(measurements.notes)
    _check_enough(measurements, "training")
    if validation is not None:
        _check_enough(validation, "validation", minimum=1)
    if isinstance(sigmas, tuple):
        sigmas = Sigmas(*sigmas, estimated=False)
    user_sigmas = sigmas is not None
    sig = sigmas or Sigmas()
    known = set()
    if known_base is not None:
        base, known = known_base, known | {"base"}
    if known_markers:
        markers = {**(markers or {}), **known_markers}
        known |= {f"marker{k}" for k in known_markers}
    say(f"{len(measurements)} poses, {measurements.equations_per_pose} equations per pose")

    with warnings.catch_warnings(), _numerical_failures(measurements):
        warnings.simplefilter("ignore", RuntimeWarning)
        if base is None or markers is None or set(markers) != {m.index for m in measurements.markers}:
            say("closed-form sensor-to-base and marker frames")
            b0, m0 = initial_frames(robot, measurements)
            base = b0 if base is None else base
            markers = {**m0, **(markers or {})}
        nominal_prob = build_problem(robot, measurements, "frames", sig, base=base, markers=markers,
                                     known=known)
        if not user_sigmas:
            # first weights from the closed-form frames' residuals: the frames-only fit then
            # rarely moves their ratio enough to need a second solve
            sig = estimate_sigmas(nominal_prob, np.zeros(nominal_prob.n), nominal_prob.n,
                                  robust=loss != "linear")
            nominal_prob.sigmas = sig
        say("fitting the frames alone (geometry nominal)")
        frames_fit = fit(robot, measurements, "frames", sig, base=base, markers=markers, loss=loss,
                         known=known)
        if not user_sigmas:  # one re-weighting round (the model's fit re-weights again)
            frames_fit, sig = reweighted(
                lambda s, start: fit(robot, measurements, "frames", s, base=base,
                                     markers=markers, loss=loss, start=start, known=known),
                frames_fit, robust=loss != "linear", rounds=1)
        selection: Selection | None = None
        if params == "auto":
            cands = _usable_candidates(robot, measurements, notes)
            say("comparing the candidates' parameter spans")
            twins = same_span_as(robot, measurements, cands, sig, base=base, markers=markers)
            for b, (a, _) in twins.items():
                notes.append(f"candidate {b!r} spans the same parameter space as {a!r} on these "
                             "poses: not cross-validated again, its held-out figures apply")
            units = sig if user_sigmas else _score_units(robot, measurements, cands, sig,
                                                         frames_fit, known)
            selection = cross_validate(robot, measurements, cands, sig, k=folds, loss=loss,
                                       score_sigmas=units,
                                       progress=say, prior=prior, same_span=twins, order=cv_order,
                                       known_base=known_base, known_markers=known_markers,
                                       rule=rule)
            chosen = selection.chosen
            if chosen == "shrunk":  # with the prior width the folds chose
                prior = selection.shrunk_prior
            say(f"chosen model: {chosen}")
        elif params in CANDIDATES:
            chosen = params
        else:
            raise ModelError(f"unknown params {params!r}; choose auto or one of "
                             + ", ".join(CANDIDATES))

        resid = _resolve_residual(robot, measurements, chosen, params, residual)
        if resid == "ik":
            say("actuator-space residuals through the closed-form inverse kinematics")

        def final_fit(s, start=None):
            if chosen == "frames":
                return fit(robot, measurements, "frames", s, base=base, markers=markers, loss=loss,
                           known=known,
                           start=start)
            first = start is None and solver != "lm"  # the global search once, then LM
            return fit(robot, measurements, chosen, s, base=frames_fit.base_placement(),
                       markers=frames_fit.marker_placements(), loss=loss, start=start,
                       prior=prior, known=known, residual=resid,
                       first_weights=start is None and solver == "lm",
                       solver=solver if first else "lm",
                       solver_options={"progress": say, **(solver_options or {})} if first else None)

        if chosen == "frames":  # fitted above, with these weights: nothing to fit twice
            final: Fit = frames_fit
        else:
            say(f"fitting the {chosen} model on all {len(measurements)} poses")
            final = final_fit(sig)
        first_message = final.solution.message
        # re-estimate the weights from the calibrated residuals until they settle
        unrefined = solver != "lm" and not (solver_options or {}).get("refine", True)
        if unrefined:  # the global optimizer's own answer: no LM re-fit with new weights
            notes.append(f"solver {solver} without LM refinement: the weights stay those of "
                         "the frames-only fit")
        if not (user_sigmas or chosen == "frames" or unrefined):
            final, sig = reweighted(lambda s, start: final_fit(s, start=start), final,
                                    robust=loss != "linear")
        if solver != "lm" and chosen != "frames" and solver not in final.solution.message:
            final.solution.message = (f"{first_message}; re-fitted by LM with the re-estimated "
                                      f"weights: {final.solution.message}")

    held: dict = {}
    metrics = {
        "nominal": _metrics(nominal_prob, np.zeros(nominal_prob.n), validation,
                            robot, "nominal", sig, held),
        "frames": _metrics(frames_fit.problem, frames_fit.x, validation, robot,
                           "frames", sig, held),
        "calibrated": _metrics(final.problem, final.x, validation, robot, chosen,
                               sig, held),
    }
    result = CalibrationResult(robot=robot, params=chosen, fit=final, frames_fit=frames_fit,
                               sigmas=sig, metrics=metrics, selection=selection, notes=notes,
                               n_train=len(measurements),
                               n_validation=0 if validation is None else len(validation),
                               validation=validation)
    result.diagnostics = check_diagnostics(result, plausible, loss, user_sigmas)
    result.totals = {"residual_evaluations": Problem.evaluations - evals0,
                     "wall_time_s": time.perf_counter() - t0}
    for dg in result.diagnostics:
        say(f"warning: {dg.message}")
    say("done")
    return result


@functools.lru_cache(maxsize=1)
def _blas_pools():
    """threadpoolctl's view of the BLAS/OpenMP pools, found once per process (finding the
    libraries costs ~1 ms, 5 % of a small calibration)."""
    from threadpoolctl import ThreadpoolController
    return ThreadpoolController()


def _resolve_residual(robot, meas, chosen: str, params: str, residual: str) -> str:
    from .problem import _check_ik, ik_link
    if residual not in ("auto", "pose", "ik"):
        raise InvalidArgument(f"residual={residual!r}: auto, pose or ik")
    if residual == "pose" or chosen == "frames":
        return "pose"
    if residual == "ik":
        _check_ik(robot, meas, chosen)  # says why it does not apply
        return "ik"
    if params == "auto" or ik_link(robot) is None:
        return "pose"
    try:
        _check_ik(robot, meas, chosen)
    except ModelError:
        return "pose"
    return "ik"


def _check_enough(meas: Measurements, what: str, minimum: int = 3) -> None:
    """The frames alone need three poses (positions of one marker determine a rigid
    transform from three non-collinear points)."""
    if len(meas) < minimum:
        raise NotEnoughData(len(meas), 6 + sum(6 if m.has_orientation else 3
                                               for m in meas.markers),
                            meas.equations_per_pose, source=meas.source)


@contextlib.contextmanager
def _numerical_failures(meas: Measurements):
    """Numerical breakdowns (degenerate data) as one error naming the data."""
    try:
        yield
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        raise KincalError(f"{meas.source}: the measurements do not determine the problem "
                          f"({exc}): too few or degenerate poses (all alike, collinear "
                          "points), or constant joint readings") from exc


__all__ = ["calibrate", "KincalError"]
