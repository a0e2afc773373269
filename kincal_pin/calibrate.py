"""calibrate(): the main job, from a robot and measurements to a CalibrationResult."""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pinocchio as pin

from .diagnostics import NOT_CONVERGED, PLAUSIBLE, implausible, objective, verdict
from .diagnostics import check as check_diagnostics
from .errors import InvalidArgument, KincalError, ModelError, NotEnoughData
from .fit import Fit, estimate_sigmas, fit, noise_sigmas, reweighted
from .measurements.dataset import Measurements
from .metrics import error_metrics, per_pose_errors, pose_uncertainty
from .options import CalibrationOptions, FitOptions
from .parameters import models
from .parameters.models import FRAMES
from .problem import Problem, Sigmas, build_problem
from .progress import stage_messages
from .result import CalibrationResult, ModelMetrics
from .robot import Robot, load_robot
from .selection import Selection, choose, same_span_as
from .solvers.frames_init import initial_frames

_EMPTY: Mapping = MappingProxyType({})
log = logging.getLogger(__name__)


def _usable_candidates(robot: Robot, meas: Measurements) -> tuple[list[str], tuple]:
    """The registry's models ``auto`` considers that apply to this robot and these marker
    links, and a note for each left out."""
    out: list[str] = []
    notes: tuple[str, ...] = ()
    for kind in models.names(auto=True):
        model = models.get(kind)
        if not model.offered_for(robot):
            continue  # (physical without declared parameters): nothing to say
        try:
            model.blocks(robot, meas)
        except ModelError as exc:
            notes += (f"candidate {kind!r} skipped: {exc}",)
            continue
        out.append(kind)
    return out, notes


def _score_units(robot, meas, cands, sig, frames_fit, known) -> Sigmas:
    """Noise sigmas for the model choice's scores (``fit.noise_sigmas``: one linearized step
    of the richest geometric candidate, ``noise_rank`` in the registry), or the frames-only
    ones when it cannot be built."""
    ranked = sorted((models.get(k).noise_rank, k) for k in cands
                    if models.get(k).noise_rank is not None)
    if not ranked:
        return sig
    try:
        return noise_sigmas(robot, meas, sig, frames_fit.base_placement(),
                            frames_fit.marker_placements(), known, kind=ranked[0][1])
    except KincalError:
        return sig


def _pose_problem(robot, meas, prob, sigmas) -> Problem:
    """The pose-residual problem of ``prob``'s model on ``meas``, about ``prob``'s frames and
    targets (its references): the same parameters, other poses or rows."""
    return build_problem(robot, meas, prob.kind, sigmas, base=prob.base.reference,
                         markers={k: b.reference for k, b in prob.markers.items()},
                         targets=prob.target_references)


def _metrics(prob, x, validation, robot, kind, sigmas, held: dict | None = None,
             fit: Fit | None = None):
    """Figures of ``prob`` at ``x`` on its poses and on ``validation``; ``held`` keeps the
    validation problems by model and frames (the nominal and frames-only models share one).
    With ``fit`` (the calibrated model's) and validation data, also its own uncertainty at
    each held-out pose and at each training pose left out (``metrics.pose_uncertainty``)."""
    train = prob.errors(x)
    out = ModelMetrics(kind=kind, train=error_metrics(train), train_per_pose=per_pose_errors(train))
    if validation is not None:
        key = (prob.kind, prob.base.reference.homogeneous.tobytes(),
               tuple((k, b.reference.homogeneous.tobytes()) for k, b in prob.markers.items()),
               tuple((k, v.tobytes()) for k, v in prob.target_references.items()))
        held = {} if held is None else held
        if key not in held:
            held[key] = _pose_problem(robot, validation, prob, sigmas)
        vp = held[key]
        val = vp.errors(x)
        out.validation = error_metrics(val)
        out.validation_per_pose = per_pose_errors(val)
        if fit is not None:
            # the training poses left out, on the validation figures' (pose) rows
            tp = (fit.problem if fit.problem.residual_kind == "pose" else
                  _pose_problem(robot, prob.meas, prob, sigmas))
            ut, uv = pose_uncertainty(fit, tp, left_out=True), pose_uncertainty(fit, vp)
            if ut is not None and uv is not None:
                out.train_uncertainty, out.validation_uncertainty = ut.tolist(), uv.tolist()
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
              blas_threads: int | None = 1, only=None, exclude=None) -> CalibrationResult:
    """Identify the robot's geometric errors from measurements.

    Args:
        robot: a Robot, or anything ``load_robot`` accepts.
        measurements: training measurements (``read_csv`` or ``from_arrays``).
        params: "auto" (cross-validated choice among the models of the registry,
            ``parameters/models.py``, that auto considers), or one of their names
            (``kincal_pin.CANDIDATES``): frames, offsets, physical, full, dh, mdh, compliant,
            "shrunk" (full with a Gaussian prior toward nominal, ``prior``); or parameter
            names / globs separated by commas ("joint2.tx,joint3.*"): those parameters of
            the simplest model that has them all (``parameters.subset.model_for``), the
            others held at nominal.
        only, exclude: globs (a comma-separated string or a sequence) of the chosen model's
            geometric parameters to estimate / to hold at nominal (ablations; not with
            params="auto"); a glob matching no parameter is an error listing the names.
        validation: held-out measurements for the report (never used to fit).
        sigmas: measurement noise (position [m], orientation [rad]) used as weights; default
            estimated from the residuals (two passes), starting from (1 mm, 0.01 rad).
        loss: "linear", or a robust "huber" / "soft_l1" (threshold 3 sigma).
        folds: k of k-fold cross-validation for params="auto"; default leave-one-out up to
            30 poses, 5-fold beyond.
        base, markers: known sensor-to-base and marker placements to start from (default:
            closed-form estimates).
        verbose: progress messages at INFO level on the ``kincal_pin.calibrate`` logger (else
            DEBUG); ``logging.basicConfig(level=logging.INFO)`` shows them.
        plausible: corrections beyond (length [m], angle [rad]) are flagged in the
            diagnostics (``result.diagnostics``) and make the fit not converged; default
            (20 mm, 2 deg).
        prior: standard deviations (length [m], angle [rad]) of the ``shrunk`` model's
            Gaussian prior on the geometric errors; default (1 mm, 0.1 deg). With
            params="auto" the base of the widths tried (x10, x3, x1, x0.3, x0.1, chosen by
            the folds).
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
    opts = CalibrationOptions(
        params=params, sigmas=Sigmas.given(sigmas), loss=loss, folds=folds, base=base,
        markers=markers or {}, verbose=verbose, plausible=plausible, prior=prior,
        known_base=known_base, known_markers=known_markers or {}, cv_order=cv_order,
        residual=residual, solver=solver, solver_options=solver_options or {}, rule=rule,
        only=only or (), exclude=exclude or ())
    with _blas_limit(blas_threads):  # the whole job with a limited BLAS pool
        return run(robot, measurements, validation, opts)


def run(robot: Robot | str, measurements: Measurements, validation: Measurements | None,
        opts: CalibrationOptions) -> CalibrationResult:
    """The calibration pipeline: read -> frames -> candidates -> choose -> final fit ->
    metrics -> result, each stage a function of the stages before (frozen outputs)."""
    from .counters import evaluations
    evals0, t0 = evaluations(), time.perf_counter()
    job = _read(robot, measurements, validation, opts)
    with warnings.catch_warnings(), _numerical_failures(measurements):
        warnings.simplefilter("ignore", RuntimeWarning)
        start = _frames(job)
        cands = _candidates(job, start)
        choice = _choose(job, start, cands)
        final = _final_fit(job, start, choice)
    metrics = _figures(job, start, choice, final)
    return _result(job, start, cands, choice, final, metrics, evals0, t0)


# ------------------------------------------------------------------------ the stages
@dataclass(frozen=True)
class _Job:
    """Stage read: the robot loaded, the data checked, what the user should know."""

    robot: Robot
    meas: Measurements
    validation: Measurements | None
    opts: CalibrationOptions
    say: Callable
    notes: tuple


@dataclass(frozen=True)
class _Start:
    """Stage frames: the closed-form frames' problem (nominal geometry), the frames-only
    fit, the weights after it, and the options every later fit starts from."""

    nominal: Problem
    frames_fit: Fit
    sigmas: Sigmas
    options: FitOptions


@dataclass(frozen=True)
class _Candidates:
    """Stage candidates: the models to choose among (the one given, or auto's usable ones),
    those with the same span as an earlier one, and why some were left out."""

    names: tuple
    twins: Mapping
    notes: tuple


@dataclass(frozen=True)
class _Choice:
    """Stage choose: the model, its prior, the residual kind of its final fit."""

    model: str
    selection: Selection | None
    prior: tuple | None
    residual: str


@dataclass(frozen=True)
class _Final:
    """Stage final fit: the fit (its verdict decided), the weights, what to note."""

    fit: Fit
    sigmas: Sigmas
    notes: tuple
    #: its corrections beyond the plausible range (``diagnostics.implausible``), found once
    #: for the verdict and the diagnostics; None: not looked at (the frames-only fit)
    implausible: list | None = None


def _read(robot, measurements, validation, opts: CalibrationOptions) -> _Job:
    if not isinstance(robot, Robot):
        robot = load_robot(robot)
    _check_enough(measurements, "training")
    if validation is not None:
        _check_enough(validation, "validation", minimum=1)
    say = stage_messages(log, "kincal", opts.verbose)
    say(f"{len(measurements)} poses, {measurements.equations_per_pose} equations per pose")
    opts, subset_notes = _resolve_subset(robot, measurements, opts)
    known = tuple(sorted(opts.known))
    if known:  # what the report's frames rows mean: registered, not fitted
        subset_notes += (f"registered frames (known, fixed, not estimated): "
                         f"{', '.join(known)}",)
    return _Job(robot, measurements, validation, opts, say,
                tuple(robot.notes) + tuple(measurements.notes) + subset_notes)


def _resolve_subset(robot, meas, opts: CalibrationOptions) -> tuple:
    """``params`` given as names / globs: the model that has them, those as ``only``; the
    subset checked against the model's names (an error before any work) and a note of the
    parameters held at nominal."""
    from .parameters.subset import is_pattern_list, model_for, split_patterns
    if is_pattern_list(opts.params):
        if opts.only:
            raise ModelError(f"params {opts.params!r} names the parameters already: give "
                             "only= with a model name (params='full', only=...)")
        opts = dataclasses.replace(opts, params=model_for(robot, meas, opts.params),
                                   only=split_patterns(opts.params))
    subset = opts.subset
    if subset is None:
        return opts, ()
    names = [p.name for b in models.get(opts.params).blocks(robot, meas) for p in b.parameters]
    held = [n for n, h in zip(names, subset.held(names, opts.params), strict=True) if h]
    shown = ", ".join(held[:20]) + (f", ... ({len(held)} in all)" if len(held) > 20 else "")
    return opts, (f"parameter subset ({subset.describe()}): {len(names) - len(held)} of the "
                  f"{len(names)} {opts.params} parameters estimated, {len(held)} held at "
                  f"nominal" + (f": {shown}" if held else ""),)


def _frames(job: _Job) -> _Start:
    robot, meas, opts, say = job.robot, job.meas, job.opts, job.say
    base, markers = opts.start_base, opts.start_markers
    if base is None or set(markers) != {m.index for m in meas.markers}:
        say("closed-form sensor-to-base and marker frames")
        b0, m0 = initial_frames(robot, meas)
        base = b0 if base is None else base
        markers = {**m0, **markers}
    o = FitOptions(robot, meas, opts.sigmas or Sigmas(), base=base, markers=markers,
                   known=opts.known, loss=opts.loss, subset=opts.subset)
    nominal = build_problem(robot, meas, FRAMES, o.sigmas, base=base, markers=markers,
                            known=opts.known)
    if not opts.user_sigmas:
        # first weights from the closed-form frames' residuals: the frames-only fit then
        # rarely moves their ratio enough to need a second solve
        o = o.but(sigmas=estimate_sigmas(nominal, np.zeros(nominal.n), nominal.n,
                                         robust=o.robust))
    say("fitting the frames alone (geometry nominal)")
    frames_fit, sig = fit(**o.fit_args(FRAMES)), o.sigmas
    if not opts.user_sigmas:  # one re-weighting round (the model's fit re-weights again)
        frames_fit, sig = reweighted(
            lambda s, start: fit(**o.but(sigmas=s).fit_args(FRAMES), start=start),
            frames_fit, robust=o.robust, rounds=1)
    return _Start(nominal, frames_fit, sig, o.but(sigmas=sig))


def _candidates(job: _Job, start: _Start) -> _Candidates:
    if job.opts.params != "auto":
        return _Candidates((job.opts.params,), _EMPTY, ())
    cands, notes = _usable_candidates(job.robot, job.meas)
    job.say("comparing the candidates' parameter spans")
    twins = same_span_as(job.robot, job.meas, cands, start.sigmas, base=start.options.base,
                         markers=dict(start.options.markers or {}))
    notes += tuple(f"candidate {b!r} spans the same parameter space as {a!r} on these "
                   "poses: not cross-validated again, its held-out figures apply"
                   for b, (a, _) in twins.items())
    return _Candidates(tuple(cands), MappingProxyType(twins), notes)


def _choose(job: _Job, start: _Start, cands: _Candidates) -> _Choice:
    opts = job.opts
    selection, chosen, prior = None, cands.names[0], opts.prior
    if opts.params == "auto":
        units = (start.sigmas if opts.user_sigmas else
                 _score_units(job.robot, job.meas, cands.names, start.sigmas, start.frames_fit,
                              opts.known))
        # the folds refit the frames too: only the known ones are given
        folds = FitOptions(job.robot, job.meas, start.sigmas, base=opts.known_base,
                           markers=opts.known_markers or None, known=opts.known,
                           loss=opts.loss, prior=opts.prior)
        selection = choose(folds, cands.names, k=opts.folds, progress=job.say,
                           same_span=dict(cands.twins), order=opts.cv_order, rule=opts.rule,
                           score_sigmas=units)
        chosen = selection.chosen
        if models.get(chosen).prior_widths:  # with the prior width the folds chose
            prior = selection.shrunk_prior
        job.say(f"chosen model: {chosen}")
    resid = _resolve_residual(job.robot, job.meas, chosen, opts.params, opts.residual)
    if resid == "ik":
        job.say("actuator-space residuals through the closed-form inverse kinematics")
    return _Choice(chosen, selection, prior, resid)


def _final_fit(job: _Job, start: _Start, choice: _Choice) -> _Final:
    opts, say = job.opts, job.say
    if choice.model == FRAMES:  # fitted by the frames stage, with these weights
        return _Final(start.frames_fit, start.sigmas, ())
    fr = start.frames_fit
    o = start.options.but(base=fr.base_placement(), markers=fr.marker_placements(),
                          prior=choice.prior, residual=choice.residual)
    solver = opts.solver
    from .solvers.global_opt import GLOBAL_SOLVERS
    is_global = solver in GLOBAL_SOLVERS

    def final_fit(s, start=None):
        first = start is None and is_global  # the global search once, then LM
        return fit(**o.but(sigmas=s).fit_args(choice.model), start=start,
                   first_weights=start is None and not is_global,
                   solver=solver if (first or not is_global) else "lm",
                   solver_options={"progress": say, **opts.solver_options} if first else None)

    say(f"fitting the {choice.model} model on all {len(job.meas)} poses")
    final, sig = final_fit(start.sigmas), start.sigmas
    first_message = final.solution.message
    notes: tuple[str, ...] = ()
    if opts.unrefined:  # the global optimizer's own answer: no LM re-fit with new weights
        notes = (f"solver {solver} without LM refinement: the weights stay those of the "
                 "frames-only fit",)
    elif not opts.user_sigmas:
        # re-estimate the weights from the calibrated residuals until they settle
        final, sig = reweighted(lambda s, start: final_fit(s, start=start), final,
                                robust=o.robust)
    message = final.solution.message
    if is_global and solver not in message:
        message = (f"{first_message}; re-fitted by LM with the re-estimated weights: "
                   f"{message}")
    # the verdict: the frames-only fit is this problem at x = 0 (its frames the references)
    r0 = _at_frames_fit(final.problem, fr)
    big = implausible(final, opts.plausible)
    reason = verdict(final, objective(r0, opts.loss), opts.plausible, opts.loss, big=big)
    converged = final.solution.converged and reason is None
    if reason is not None:
        message = f"{NOT_CONVERGED} {reason} (the solver: {message})"
    if (converged, message) != (final.solution.converged, final.solution.message):
        final = dataclasses.replace(final, solution=dataclasses.replace(
            final.solution, converged=converged, message=message))
    return _Final(final, sig, notes, big)


def _at_frames_fit(prob: Problem, fr: Fit) -> np.ndarray:
    """The weighted residuals of ``prob`` at x = 0: the nominal geometry about the frames of
    the frames-only fit ``fr`` (its references), the predictions of ``fr`` at its solution.
    Where the rows are the same (pose rows of the same measurements, no tool-point targets:
    those ``prob`` starts from their closed form), ``fr``'s own residuals there, weighted
    by ``prob``'s sigmas instead of ``fr``'s (the prior's rows, if any, are zero at x = 0):
    no evaluation (one forward kinematics per pose: 3 ms at 1000 poses). Otherwise
    evaluated, and the residuals the problem kept for ``errors()`` at the solution kept."""
    fp, rf = fr.problem, fr.solution.residuals
    m = prob.n_measurement_residuals
    if (rf is not None and fp.meas is prob.meas and prob.residual_kind == "pose"
            and fp.residual_kind == "pose" and not prob.targets and not fp.targets
            and len(rf) == fp.n_measurement_residuals == m):
        r0 = np.zeros(prob.n_residuals)
        for blk in prob.layout:  # unweighted by fr's sigmas, weighted by prob's
            r0[blk.rows] = rf[blk.rows] * (prob.layout.sigma_of(blk, fp.sigmas)
                                           / prob.layout.sigma_of(blk, prob.sigmas))
        return r0
    return prob.residuals_elsewhere(np.zeros(prob.n))


def _figures(job: _Job, start: _Start, choice: _Choice, final: _Final) -> dict:
    held: dict = {}
    nominal, fr, sig = start.nominal, start.frames_fit, final.sigmas
    return {
        "nominal": _metrics(nominal, np.zeros(nominal.n), job.validation, job.robot,
                            "nominal", sig, held),
        "frames": _metrics(fr.problem, fr.x, job.validation, job.robot, FRAMES, sig, held),
        "calibrated": _metrics(final.fit.problem, final.fit.x, job.validation, job.robot,
                               choice.model, sig, held, fit=final.fit),
    }


def _result(job: _Job, start: _Start, cands: _Candidates, choice: _Choice, final: _Final,
            metrics: dict, evals0: int, t0: float) -> CalibrationResult:
    from .counters import evaluations
    opts = job.opts
    result = CalibrationResult(
        robot=job.robot, params=choice.model, fit=final.fit, frames_fit=start.frames_fit,
        sigmas=final.sigmas, metrics=metrics, selection=choice.selection,
        notes=list(job.notes + cands.notes + final.notes), n_train=len(job.meas),
        n_validation=0 if job.validation is None else len(job.validation),
        validation=job.validation)
    found = check_diagnostics(result, opts.plausible, opts.loss, opts.user_sigmas,
                              big=final.implausible)
    totals = {"residual_evaluations": evaluations() - evals0,
              "wall_time_s": time.perf_counter() - t0}
    for dg in found:
        job.say(f"warning: {dg.message}")
    job.say("done")
    return dataclasses.replace(result, diagnostics=found, totals=totals)


def _blas_limit(threads: int | None):
    """threadpoolctl's limit of the BLAS pool to ``threads`` (None: the pool as it is)."""
    if threads is None:
        return contextlib.nullcontext()
    return _blas_pools().limit(limits=threads)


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
    if residual == "pose" or chosen == FRAMES:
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
