"""Model choice that protects held-out accuracy: cross-validation over candidate models.

Each fold refits everything a user would refit (frames by closed form + LM, then the
candidate's geometry) on the training poses only, and scores the held-out poses. The
score is the mean weighted squared error per held-out pose (with a robust loss, squares capped
at 5 sigmas), with the same sigmas for every candidate, so position and orientation
count as the data's own noise says. The candidate
with the lowest score wins; a simpler one (fewer effective parameters) wins ties within 1 %.
The shrunk model's prior width is chosen by the same folds (``PRIOR_SCALES``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import KincalError
from .measurements.dataset import Measurements
from .options import FitOptions, known_frames
from .parameters import models
from .parameters.models import FRAMES, PRIOR
from .problem import Sigmas, build_problem
from .progress import steps
from .robot import Robot

#: widths tried for the shrunk model's prior, as multiples of its base prior (the default
#: ``models.PRIOR`` or the user's), widest first (``search_widths``)
PRIOR_SCALES = (10.0, 3.0, 1.0, 0.3, 0.1)


def search_widths(score_of, scales=PRIOR_SCALES, start: float = 1.0) -> None:
    """Call ``score_of(f)`` (a held-out score, lower is better, or None when no fold could
    score width x``f``) on the widths ``scales`` (widest first) a search needs: ``start``
    first, then wider while the score improves, else narrower while it improves. A width
    that cannot be scored ends the widening (wider priors fail first: on a closed-loop robot
    a fold's fit leaves a held-out pose where the loops do not close) and is passed over
    when narrowing (from ``start`` too, when it fails itself). On scores that fall and then
    rise with the width this finds the lowest, as a sweep from the widest inward does, with
    fewer widths, and the widest (the costliest fits: the most evaluations) only where the
    wider widths keep improving (hybrid5dof, README's 100 poses: x10's folds 241 s of 632)."""
    i0 = scales.index(start)
    best = None
    i = i0
    while i < len(scales):  # the start, or the first narrower width that can be scored
        best = score_of(scales[i])
        if best is not None:
            break
        i += 1
    if best is None:
        return
    widened = False
    if i == i0:  # (widen only from the start)
        for f in reversed(scales[:i0]):
            s = score_of(f)
            if s is None or s >= best:
                break
            best, widened = s, True
    if widened:  # the score improved on widening: the narrower side is not tried
        return
    for f in scales[i + 1:]:
        s = score_of(f)
        if s is None:
            continue
        if s >= best:
            break
        best = s


@dataclass
class CandidateScore:
    """Held-out figures of one candidate (None where it could not be fitted)."""

    kind: str
    n_parameters: int | None = None
    n_identifiable: int | None = None
    #: effective number of fitted parameters (= identifiable ones, fewer with a prior)
    n_effective: float | None = None
    score: float | None = None
    #: standard error of the score (spread of the held-out poses' scores / sqrt(count))
    score_se: float | None = None
    position_rms_m: float | None = None
    orientation_rms_rad: float | None = None
    note: str = ""


@dataclass
class Selection:
    """Cross-validation result: the scores, the folds scheme, and the chosen candidate."""

    scheme: str
    scores: list = field(default_factory=list)
    chosen: str = "frames"
    #: candidates whose score is within 1 % of the best, when more than one (a tie)
    tie: list = field(default_factory=list)
    #: the candidate with the lowest score
    best: str = ""
    #: the one-standard-error rule's choice: the simplest candidate (fewest effective
    #: parameters) whose score is within one standard error of the best's
    one_se: str = ""
    #: the rule that chose: "1%" (the tie rule) or "1se"
    rule: str = "1%"
    #: the shrunk candidate's prior (length [m], angle [rad]) chosen by the folds, or None
    shrunk_prior: tuple | None = None
    #: the scores' units: noise sigmas (position [m], orientation [rad])
    units: tuple | None = None

    @property
    def RULE_1SE(self) -> str:
        return ("the one-standard-error rule: of the candidates whose score is within one "
                "standard error of the best's, the one with the fewest effective parameters "
                f"(then the order {', '.join(models.names())})")

    @property
    def RULE(self) -> str:
        return ("lowest held-out score; candidates within 1 % of the best are a tie, broken by "
                "the fewest effective parameters (identifiable ones, fewer with a prior; to "
                f"0.1), then by the order {', '.join(models.names())}")

    def table(self) -> str:
        lines = [f"model choice by {self.scheme} (held-out figures; lower is better):",
                 f"  {'model':8s} {'params':>6s} {'ident.':>6s} {'eff.':>6s} {'score':>9s} "
                 f"{'± SE':>8s} {'pos RMS [mm]':>12s} {'ori RMS [deg]':>13s}"]
        for s in self.scores:
            if s.score is None:
                lines.append(f"  {s.kind:8s} not fitted: {s.note}")
                continue
            ori = ("-" if s.orientation_rms_rad is None
                   else f"{np.rad2deg(s.orientation_rms_rad):.4f}")
            pos = "-" if s.position_rms_m is None else f"{1e3 * s.position_rms_m:.4f}"
            mark = "  <- chosen" if s.kind == self.chosen else ""
            lines.append(f"  {s.kind:8s} {s.n_parameters:6d} {s.n_identifiable:6d} "
                         f"{s.n_effective:6.1f} {s.score:9.4g} {s.score_se:8.3g} "
                         f"{pos:>12s} {ori:>13s}{mark}")
        for s in self.scores:
            if s.score is not None and s.note:
                lines.append(f"  {s.kind}: {s.note}")
        if len(self.tie) > 1 and self.rule == "1%":
            lines.append(f"  tie: {', '.join(self.tie)} score within 1 % of the best; kept "
                         f"{self.chosen}")
        if self.units is not None:
            lines.append(f"  score: mean squared error per held-out pose, in units of the noise "
                         f"({1e3 * self.units[0]:.4g} mm, {np.rad2deg(self.units[1]):.4g} deg)")
        if self.rule == "1se":
            lines.append(f"  rule: {self.RULE_1SE}; ± SE: standard error of the score over the "
                         "held-out poses")
        else:
            lines.append(f"  rule: {self.RULE}; ± SE: standard error of the score over the "
                         "held-out poses")
            lines.append(f"  the one-standard-error rule (rule='1se') would choose {self.one_se}: "
                         f"the simplest model within one SE of {self.best}'s score")
        return "\n".join(lines)


def _score(z: np.ndarray, loss: str, cap: float = 5.0) -> np.ndarray:
    """Held-out cost per pose of weighted residuals ``z`` (N, 3): their squares, capped at
    ``cap`` sigmas when the fit uses a robust loss (a gross outlier among the held-out poses
    then costs every candidate the same, and does not pick the model)."""
    z2 = np.square(z)
    if loss != "linear":
        z2 = np.minimum(z2, cap * cap)
    return z2.sum(axis=1)


def folds(n: int, k: int | None, seed: int = 0, order: str = "random"):
    """Index arrays of the held-out poses.

    ``order="random"``: leave-one-out when k is None and n <= 30, else k-fold (default 5)
    on a seeded permutation. ``order="acquisition"``: k contiguous blocks in row order
    (default 5), so that a pose is never predicted from its neighbours in time."""
    if order == "acquisition":
        k = max(2, min(5 if k is None else k, n))
        return (f"{k}-fold cross-validation by acquisition order (contiguous blocks)",
                [b for b in np.array_split(np.arange(n), k)])
    if k is None:
        k = n if n <= 30 else 5
    k = max(2, min(k, n))
    perm = np.random.default_rng(seed).permutation(n)
    scheme = "leave-one-out" if k == n else f"{k}-fold cross-validation"
    return scheme, [np.sort(perm[i::k]) for i in range(k)]


def same_span_as(robot: Robot, meas: Measurements, candidates, sigmas: Sigmas,
                 base=None, markers=None) -> dict:
    """{candidate: (earlier candidate with the same parameter span, the candidate's own
    parameter count)}: two error models whose
    identification Jacobians (frames included, at the nominal model, on all poses) span the
    same space fit the data identically to first order, so cross-validating both is wasted
    work (full and mdh on a UR10, full, dh and mdh on TALOS's arm)."""
    from .identifiability import analyze

    J, rank, size = {}, {}, {}
    for kind in candidates:
        if kind == FRAMES or models.get(kind).prior is not None:
            continue  # (a prior makes the fit differ from an unregularized twin's)
        prob = build_problem(robot, meas, kind, sigmas, base=base, markers=markers)
        _, Jk = prob.residuals(np.zeros(prob.n), jacobian=True, kinematic=True)
        Jk = Jk[:prob.n_measurement_residuals]
        J[kind] = Jk
        size[kind] = prob.n
        # spans compared by numerical rank alone (unique=0): the conditioning test's choice
        # of which near-dependent parameter to drop depends on the parameterization
        rank[kind] = analyze(Jk, prob.names, [q.group for q in prob.parameters],
                             unique=0.0).rank
    out: dict = {}
    kinds = list(J)
    for i, b in enumerate(kinds):
        for a in kinds[:i]:
            if a in out or rank[a] != rank[b]:
                continue
            both = np.hstack([J[a], J[b]])
            union = analyze(both, [str(c) for c in range(both.shape[1])],
                            ["placement"] * both.shape[1], unique=0.0)
            if union.rank == rank[a]:
                out[b] = (a, size[b])
                break
    return out


def cross_validate(robot: Robot, meas: Measurements, candidates, sigmas: Sigmas,
                   k: int | None = None, loss: str = "linear", progress=None,
                   prior=None, same_span: dict | None = None, known_base=None,
                   known_markers: dict | None = None, order: str = "auto",
                   rule: str = "1%", score_sigmas: Sigmas | None = None) -> Selection:
    """Cross-validate ``candidates`` on ``meas``; ``sigmas``: the weights each fold's fits
    start from (re-estimated in the fold when ``sigmas.estimated``); ``score_sigmas``: the
    units of the held-out score, the same for every candidate (default ``sigmas``).
    ``choose`` with these as the options."""
    options = FitOptions(robot, meas, sigmas, base=known_base, markers=known_markers,
                         known=known_frames(known_base, known_markers), loss=loss, prior=prior)
    return choose(options, candidates, k=k, progress=progress, same_span=same_span,
                  order=order, rule=rule, score_sigmas=score_sigmas)


def choose(options: FitOptions, candidates, k: int | None = None, progress=None,
           same_span: dict | None = None, order: str = "auto", rule: str = "1%",
           score_sigmas: Sigmas | None = None) -> Selection:
    """Cross-validate ``candidates`` with the fits' ``options`` (their measurements, the
    weights each fold's fits start from, the known frames as ``base``/``markers``, the loss
    and the base of a prior's widths); see ``cross_validate``."""
    from .fit import fit, reweighted

    meas, sigmas, loss = options.measurements, options.sigmas, options.loss
    if order == "auto":
        order = "acquisition" if meas.ordered else "random"
    scheme, test_sets = folds(len(meas), k, order=order)
    units = score_sigmas or sigmas
    sel = Selection(scheme, units=(units.position, units.orientation))
    n = len(meas)
    same_span = same_span or {}
    fold_cache: dict = {}

    def fold(i):
        """Training and held-out poses of fold i, and its frames-only fit (the same for
        every candidate: made once)."""
        if i not in fold_cache:
            test = test_sets[i]
            tr, te = meas.subset(np.setdiff1d(np.arange(n), test)), meas.subset(test)
            fr = fit(**options.but(measurements=tr).fit_args(FRAMES))
            fold_cache[i] = (tr, te, fr)
        return fold_cache[i]

    def score(kind, kind_prior) -> CandidateScore:
        sc = CandidateScore(kind)
        sq_p, sq_o, per_pose = [], [], []
        try:
            for i in range(len(test_sets)):
                tr, te, fr = fold(i)
                if kind == FRAMES:
                    res = fr
                else:
                    def refit(s, start=None, tr=tr, fr=fr):
                        o = options.but(measurements=tr, sigmas=s, base=fr.base_placement(),
                                        markers=fr.marker_placements(), prior=kind_prior)
                        return fit(**o.fit_args(kind), start=start, first_weights=start is None)
                    res = refit(sigmas)
                    if sigmas.estimated:  # the weights re-estimated as the final fit's are:
                        # with a prior they weigh the data against it (the frames-only
                        # residuals' scale would make the compliant model's prior win)
                        res, _ = reweighted(refit, res, robust=options.robust)
                prob = res.problem
                held = build_problem(options.robot, te, kind, sigmas, base=prob.base.reference,
                                     markers={j: b.reference for j, b in prob.markers.items()},
                                     targets=prob.target_references)
                pose_score = np.zeros(len(te))
                for dp, da in held.errors(res.x).values():
                    if dp is not None:
                        sq_p.append(np.sum(dp ** 2, axis=1))
                        pose_score += _score(dp / units.position, loss)
                    if da is not None:
                        sq_o.append(np.sum(da ** 2, axis=1))
                        pose_score += _score(da / units.orientation, loss)
                per_pose.append(pose_score)
                sc.n_parameters = res.problem.n
                sc.n_identifiable = res.identifiability.rank
                sc.n_effective = res.n_effective
        except KincalError as exc:
            sc.note = str(exc)
            return sc
        pp = np.concatenate(per_pose)
        sc.score = float(pp.mean())
        sc.score_se = float(pp.std(ddof=1) / np.sqrt(len(pp))) if len(pp) > 1 else 0.0
        if sq_p:
            sc.position_rms_m = float(np.sqrt(np.mean(np.concatenate(sq_p))))
        if sq_o:
            sc.orientation_rms_rad = float(np.sqrt(np.mean(np.concatenate(sq_o))))
        return sc

    for kind in steps(candidates, "cross-validation", unit="model", label=str):
        if kind in same_span:
            twin_kind, n_params = same_span[kind]
            twin = next((x for x in sel.scores if x.kind == twin_kind), None)
            if twin is not None and twin.score is not None:
                sc = CandidateScore(**{**vars(twin), "kind": kind, "n_parameters": n_params})
                sc.note = (f"same parameter span as {twin.kind}: not cross-validated again, "
                           "its held-out figures apply")
                if progress:
                    progress(f"{scheme}: {kind} skipped (same span as {twin.kind})")
                sel.scores.append(sc)
                continue
        if not models.get(kind).prior_widths:
            if progress:
                progress(f"{scheme}: {kind}")
            sel.scores.append(score(kind, options.prior))
            continue
        # the prior's width by the same folds: from the base width (x1) outward while the
        # score improves (``search_widths``)
        base_prior = np.asarray(options.prior if options.prior is not None else PRIOR, float)
        by_width: dict[float, CandidateScore] = {}  # the widths scored (or not), in order

        def width(f: float, kind=kind, base_prior=base_prior, by_width=by_width):
            if progress:
                progress(f"{scheme}: {kind}, prior x{f:g}")
            by_width[f] = score(kind, tuple(base_prior * f))
            return by_width[f].score

        search_widths(width)
        widest = sorted(by_width.items(), key=lambda t: -t[0])  # (as the note lists them)
        tried = [(f, s.score, s) for f, s in widest if s.score is not None]
        failed = [(f, s.note) for f, s in widest if s.score is None]
        if not tried:
            sel.scores.append(list(by_width.values())[-1])
            continue
        f, _, sc = min(tried, key=lambda t: t[1])
        sel.shrunk_prior = tuple(float(v) for v in base_prior * f)
        sc.note = (f"prior {1e3 * sel.shrunk_prior[0]:.3g} mm / "
                   f"{np.rad2deg(sel.shrunk_prior[1]):.3g} deg (x{f:g} of "
                   f"{1e3 * base_prior[0]:.3g} mm / {np.rad2deg(base_prior[1]):.3g} deg) chosen "
                   "by these folds; scores " + ", ".join(f"x{g:g} {s:.4g}" for g, s, _ in tried))
        if failed:
            sc.note += "; not scored: " + "; ".join(
                f"x{g:g} ({' '.join(why.split())[:120]})" for g, why in failed)
        sel.scores.append(sc)
    fitted = [s for s in sel.scores if s.score is not None]
    if not fitted:
        raise KincalError("no candidate model could be fitted: " +
                          "; ".join(f"{s.kind}: {s.note}" for s in sel.scores))
    best = min(fitted, key=lambda s: s.score)
    within = [s for s in fitted if s.score <= best.score * 1.01]

    def simplest(scores):
        # effective counts compared as the table prints them (0.1): a prior too wide to
        # matter (29.99 against 30) does not make a model simpler; then the registry's
        # simplicity order
        return min(scores, key=lambda s: (round(s.n_effective, 1),
                                          models.simplicity(s.kind))).kind
    sel.chosen = simplest(within)
    sel.best = best.kind
    sel.tie = [s.kind for s in within] if len(within) > 1 else []
    near = [s for s in fitted if s.score <= best.score + best.score_se]
    sel.one_se = simplest(near)
    sel.rule = rule
    if rule == "1se":
        sel.chosen = sel.one_se
    elif rule != "1%":
        from .errors import InvalidArgument
        raise InvalidArgument(f"selection rule {rule!r}: 1% or 1se")
    return sel
