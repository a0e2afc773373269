"""Plausibility diagnostics: what the data say about the calibration, beyond "converged".

A least-squares solver converges on pure noise, on data of another robot, on data with gross
outliers; the numbers it returns are then garbage. These checks run after every calibration
and are printed in the report, the CLI output, the HTML report and the result file:

- ``implausible_correction``: an identified geometric correction beyond the plausible range
  (default 20 mm / 2 deg: far more than machining and assembly tolerances; settable);
- ``residuals_above_noise``: with the noise given by the user, calibrated residuals whose RMS
  is more than twice that noise;
- ``outlier_poses``: poses whose error exceeds 5 robust standard deviations (1.4826 MAD),
  named by their CSV rows;
- ``heavy_tails``: a residual distribution far from Gaussian (RMS / robust sigma > 1.5, or
  more than 1 % of the residuals beyond 4 robust sigmas; a Gaussian has 0.006 %), with the
  advice to use a robust loss;
- ``worse_than_frames``: on validation data, the calibrated model predicts worse than the
  nominal geometry with fitted frames alone;
- ``not_converged``: the solver did not report convergence.

The model-choice tie (two candidates within 1 % of the best held-out score) is stated by the
selection itself (:class:`kincal_pin.selection.Selection`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: default plausible range of geometric corrections: length [m], angle [rad]
PLAUSIBLE = (20e-3, np.deg2rad(2.0))


@dataclass
class Diagnostic:
    """One finding. ``code`` is stable (for scripts), ``message`` is for people."""

    code: str
    message: str

    def to_dict(self) -> dict:
        return asdict(self)


def _robust_sigma(v: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(v - np.median(v))))


def check(result, plausible: tuple[float, float] = PLAUSIBLE, loss: str = "linear",
          user_sigmas: bool = False) -> list[Diagnostic]:
    """The diagnostics of a CalibrationResult (see the module docstring)."""
    out: list[Diagnostic] = []
    fit = result.fit
    # --- corrections beyond the plausible range
    big = []
    for p in result.parameters():
        if not p["identifiable"] or p["group"] == "frames":
            continue
        if p["unit"] not in ("m", "rad"):
            continue  # compliances: no geometric plausibility limit
        limit = plausible[0] if p["unit"] == "m" else plausible[1]
        if abs(p["value"]) > limit:
            big.append(p)
    if big:
        big.sort(key=lambda p: -abs(p["value"]) / (plausible[0] if p["unit"] == "m" else plausible[1]))
        shown = ", ".join(
            f"{p['name']} {p['value'] * 1e3:+.1f} mm" if p["unit"] == "m"
            else f"{p['name']} {np.rad2deg(p['value']):+.2f} deg" for p in big[:4])
        out.append(Diagnostic(
            "implausible_correction",
            f"{len(big)} correction(s) beyond the plausible range ({plausible[0] * 1e3:g} mm / "
            f"{np.rad2deg(plausible[1]):g} deg): {shown}. Real geometric errors are rarely this "
            "large: check the robot model (is it this robot?), the marker links, the units and "
            "the data, before using this result"))
    # --- residual level and shape
    r = fit.solution.residuals  # at the solution, with the fit's weights
    if r is None:
        r, _ = fit.problem.residuals(fit.x, jacobian=False)
    r = r[:fit.problem.n_measurement_residuals]  # not the prior's rows
    dof = max(fit.dof, 1)
    if user_sigmas:
        ratio = float(np.sqrt(np.sum(r ** 2) / dof))
        if ratio > 2.0:
            out.append(Diagnostic(
                "residuals_above_noise",
                f"the calibrated residuals are {ratio:.1f} times the noise you gave "
                f"(sigma {result.sigmas.position * 1e3:.4g} mm / "
                f"{np.rad2deg(result.sigmas.orientation):.4g} deg): the model does not explain "
                "the data to the instrument's accuracy (unmodelled errors, wrong model, outliers)"))
    rs = _robust_sigma(r)
    if rs > 0 and len(r) >= 20:
        tail = float(np.mean(np.abs(r) > 4 * rs))
        spread = float(np.sqrt(np.mean(r ** 2)) / rs)
        if tail > 0.01 or spread > 1.5:
            advice = ("a robust loss is in use; check the rows named below" if loss != "linear"
                      else "rerun with a robust loss (--loss huber, or loss='huber'), which "
                      "down-weights them")
            out.append(Diagnostic(
                "heavy_tails",
                f"the residuals are heavy-tailed: RMS / robust sigma = {spread:.2f} (Gaussian: 1), "
                f"{100 * tail:.2f} % beyond 4 robust sigmas (Gaussian: 0.006 %); outliers pull "
                f"the least-squares fit: {advice}"))
    # --- outlier poses, by CSV row
    meas = fit.problem.meas
    errs = fit.problem.errors(fit.x)
    pos = [np.linalg.norm(dp, axis=1) for dp, _ in errs.values() if dp is not None]
    pose_err = np.max(pos, axis=0) if pos else np.zeros(0)
    med = float(np.median(pose_err)) if pos else 0.0
    mad = _robust_sigma(pose_err) if pos else 0.0
    scale = max(mad, 1e-12)
    bad = np.flatnonzero(pose_err > med + 5 * scale) if len(pose_err) >= 10 else []
    if len(bad):
        rows = ", ".join(str(int(meas.rows[i])) for i in bad[:10])
        out.append(Diagnostic(
            "outlier_poses",
            f"{len(bad)} pose(s) with a position error above {1e3 * (med + 5 * scale):.3f} mm "
            f"(median {1e3 * med:.3f} mm + 5 robust sigmas): {meas.source} row(s) {rows}"
            + (" …" if len(bad) > 10 else "")))
    # --- held-out comparison with the frames-only model
    cal, fr = result.metrics["calibrated"].validation, result.metrics["frames"].validation
    if cal is not None and fr is not None and result.params != "frames":
        worse = []
        if cal["position_m"] and fr["position_m"]:
            cp, fp = cal["position_m"]["norm"]["rms"], fr["position_m"]["norm"]["rms"]
            worse = [f"position {1e3 * cp:.4f} vs {1e3 * fp:.4f} mm"] if cp > fp else []
        if cal["orientation_rad"] and fr["orientation_rad"]:
            co, fo = cal["orientation_rad"]["norm"]["rms"], fr["orientation_rad"]["norm"]["rms"]
            if co > fo:
                worse.append(f"orientation {np.rad2deg(co):.4f} vs {np.rad2deg(fo):.4f} deg")
        if worse:
            out.append(Diagnostic(
                "worse_than_frames",
                f"on the validation data the calibrated {result.params} model predicts worse "
                f"than the nominal geometry with fitted frames ({'; '.join(worse)} RMS): the "
                "geometric corrections do not generalize (overfitting, outliers or a wrong "
                "model); prefer params='frames' or fewer parameters"))
    if not fit.solution.converged:
        out.append(Diagnostic("not_converged",
                              f"the solver did not report convergence: {fit.solution.message}"))
    return out
