"""Plots of a calibration result (matplotlib, PNG and SVG), all read from the result dict:
error per pose for each model, box plots, histograms, the spatial error map (seed 002
Figs. 7d / 9d: measured positions coloured by error), the calibrated model's own uncertainty
per pose (with validation data), and the solver's convergence."""

from __future__ import annotations

import io
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

MODELS = ("nominal", "frames", "calibrated")
COLORS = {"nominal": "#f08a24", "frames": "#9b59b6", "calibrated": "#4a78c2"}


def figure(**kw):
    """A matplotlib ``Figure`` drawn by the Agg canvas, made without pyplot: no backend is
    switched and no figure is registered anywhere (it is freed with its last reference)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def _per_pose(d: dict, split: str, kind: str):
    out = {}
    for m in MODELS:
        pp = d["metrics"][m].get(f"{split}_per_pose")
        if pp and pp.get(kind) is not None:
            out[m] = np.array(pp[kind]) * (1e3 if kind == "position_m" else np.rad2deg(1))
    return out


def _quantities(d: dict, split: str):
    q = [("position_m", "position error [mm]")] if _per_pose(d, split, "position_m") else []
    if _per_pose(d, split, "orientation_rad"):
        q.append(("orientation_rad", "orientation error [deg]"))
    return q


def per_pose(d: dict, split: str = "train"):
    qs = _quantities(d, split)
    fig = figure(figsize=(9, 3.2 * len(qs)))
    axes = fig.subplots(len(qs), 1, squeeze=False)
    for ax, (kind, label) in zip(axes[:, 0], qs, strict=True):
        for m, v in _per_pose(d, split, kind).items():
            ax.plot(np.arange(1, len(v) + 1), v, "o-", ms=3, lw=1, color=COLORS[m], label=m)
        ax.set_xlabel("pose")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    axes[0, 0].set_title(f"error per pose ({split})")
    fig.tight_layout()
    return fig


def _panels(d: dict, split: str, title: str, height: float, draw):
    """One panel per measured quantity (position, orientation); ``draw(ax, data, label)``
    fills a panel from {model: per-pose errors}."""
    qs = _quantities(d, split)
    fig = figure(figsize=(4.5 * len(qs), height))
    axes = fig.subplots(1, len(qs), squeeze=False)
    for ax, (kind, label) in zip(axes[0], qs, strict=True):
        draw(ax, _per_pose(d, split, kind), label)
    fig.suptitle(f"{title} ({split})")
    fig.tight_layout()
    return fig


def boxes(d: dict, split: str = "train"):
    def draw(ax, data, label):
        ax.boxplot(list(data.values()), tick_labels=list(data))
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    return _panels(d, split, "errors per model", 3.6, draw)


def histograms(d: dict, split: str = "train"):
    def draw(ax, data, label):
        allv = np.concatenate(list(data.values()))
        bins = np.logspace(np.log10(max(allv.min(), 1e-9)), np.log10(allv.max() * 1.01), 30)
        for m, v in data.items():
            ax.hist(v, bins=bins, alpha=0.5, color=COLORS[m], label=m)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("poses")
        ax.legend()
    return _panels(d, split, "error distribution", 3.4, draw)


def spatial_map(d: dict, split: str = "train"):
    """Measured marker positions in the sensor frame, coloured by position error."""
    pts = np.array(d["data"][split]["markers"][0]["position_m"])
    fig = figure(figsize=(10, 4.4))
    data = _per_pose(d, split, "position_m")
    shown = [m for m in ("nominal", "calibrated") if m in data]
    for k, m in enumerate(shown):
        ax = fig.add_subplot(1, len(shown), k + 1, projection="3d")
        sc = ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=data[m], cmap="viridis", s=18)
        fig.colorbar(sc, ax=ax, shrink=0.7, label="position error [mm]")
        ax.set_title(f"{m} ({split})")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    fig.suptitle("spatial error map (marker 1, sensor frame)")
    fig.tight_layout()
    return fig


def uncertainty(d: dict):
    """The calibrated model's own uncertainty per pose (``metrics.pose_uncertainty``, noise
    sigmas): at each training pose left out of the fit, and at each validation pose; a
    held-out pose above the noise (the line) and the training poses lies where the training
    poses do not determine the model."""
    m = d["metrics"]["calibrated"]
    fig = figure(figsize=(9, 3.2))
    ax = fig.subplots()
    for split, color, label in (("train", COLORS["frames"], "training poses, each left out"),
                                ("validation", COLORS["calibrated"], "validation poses")):
        u = m.get(f"{split}_uncertainty")
        if u:
            ax.plot(np.arange(1, len(u) + 1), u, "o", ms=3, color=color, label=label)
    ax.axhline(1.0, color="0.4", lw=1, ls="--", label="the measurement noise")
    ax.set_xlabel("pose")
    ax.set_ylabel("model uncertainty [noise sigmas]")
    ax.set_title(f"the calibrated {d['params']} model's own uncertainty per pose")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    return fig


def convergence(d: dict):
    h = np.array(d["solver"]["history"], float)
    fig = figure(figsize=(6, 3.2))
    ax = fig.subplots()
    ax.semilogy(np.arange(len(h)), h, "o-", color=COLORS["calibrated"])
    ax.set_xlabel("Jacobian evaluation")
    ax.set_ylabel("cost (0.5 sum of squared weighted residuals)")
    ax.set_title(f"solver convergence ({d['params']} model)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _figure_plan(d: dict) -> dict:
    """{name: function drawing it} for every plot the result supports."""
    splits = [s for s in ("train", "validation") if d["metrics"]["calibrated"].get(s)]
    plan: dict[str, Callable[[], Any]] = {}
    for s in splits:
        plan[f"per_pose_{s}"] = partial(per_pose, d, s)
        plan[f"boxes_{s}"] = partial(boxes, d, s)
        plan[f"histograms_{s}"] = partial(histograms, d, s)
        if d["data"][s]["markers"][0]["position_m"] is not None:  # not an attitude sensor
            plan[f"spatial_map_{s}"] = partial(spatial_map, d, s)
    if d["metrics"]["calibrated"].get("validation_uncertainty"):
        plan["uncertainty"] = partial(uncertainty, d)
    plan["convergence"] = partial(convergence, d)
    return plan


def all_figures(d: dict) -> dict:
    """{name: matplotlib figure} for every plot the result supports."""
    return {name: draw() for name, draw in _figure_plan(d).items()}


def figure_paths(d: dict, out_dir: str | Path, formats=("png", "svg")) -> dict:
    """{name: {format: path}} of the files ``save_figures`` writes (nothing is drawn)."""
    out_dir = Path(out_dir)
    return {name: {fmt: out_dir / f"{name}.{fmt}" for fmt in formats} for name in _figure_plan(d)}


def save_figures(d: dict, out_dir: str | Path, formats=("png", "svg"), overwrite: bool = False,
                 protect=()) -> dict:
    """Write every plot to ``out_dir`` in each format; returns {name: {format: path}}.

    Existing plot files are replaced only with ``overwrite``; ``protect`` are never."""
    from ..io.files import atomic_write_bytes, check_target

    targets = figure_paths(d, out_dir, formats)
    figs = all_figures(d)
    for by_fmt in targets.values():  # refuse before writing anything
        for p in by_fmt.values():
            check_target(p, overwrite, protect)
    for name, fig in figs.items():
        for fmt, p in targets[name].items():
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=110)
            atomic_write_bytes(p, buf.getvalue(), overwrite, protect)
    return targets


def png_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()
