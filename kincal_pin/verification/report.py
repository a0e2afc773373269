"""The verification's report: text, Markdown, HTML (plots embedded) and JSON, in the format
of seed 004's Table III (mean error ± 3σ per axis, before and after, and the improvement)
and Table IV (per pose: the commanded pose and its mean error per axis), with ISO 9283's
AP_p and RP_l per pose. Shown in mm and degrees; the JSON keeps SI units (m, rad)."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path

import numpy as np

from .iso9283 import ORIENTATION_AXES, POSITION_AXES, Accuracy
from .verify import Verification

FORMATS = {".txt": "text", ".html": "html", ".htm": "html", ".md": "markdown",
           ".json": "json"}
LABEL = {"before": "nominal commands", "after": "compensated commands"}


def _scale(axis: str) -> tuple[float, str]:
    return (1e3, "mm") if axis in POSITION_AXES else (180 / np.pi, "deg")


def table_iii(v: Verification) -> tuple[list, list]:
    """(header, rows) of seed 004's Table III: per axis mean ± 3σ before, after, improved by."""
    head = ["axis", "before (nominal)", "after (compensated)", "improved by"]
    rows = []
    for a, idx in v.after.axes.items():
        s, u = _scale(a)
        b = v.before.axes.get(a) if v.before is not None else None
        imp = v.improvement.get(a)
        rows.append([f"{a} [{u}]",
                     "–" if b is None else f"{s * b.mean:+.4f} ± {s * b.three_sigma:.4f}",
                     f"{s * idx.mean:+.4f} ± {s * idx.three_sigma:.4f}",
                     "–" if imp is None else f"{100 * imp:.2f} %"])
    return head, rows


def _degrees(v: np.ndarray | None) -> list:
    """Angles [rad] as a list in degrees (none without orientation)."""
    return [] if v is None else list(np.rad2deg(v))


def table_iv(acc: Accuracy) -> tuple[list, list]:
    """(header, rows) of seed 004's Table IV, with ISO 9283's AP_p and RP_l per pose."""
    axes = POSITION_AXES + (ORIENTATION_AXES if acc.orientation else ())
    cmd_axes = POSITION_AXES + (("roll", "pitch", "yaw") if acc.orientation else ())
    head = (["pose", "n"] + [f"{a} [{_scale(a)[1]}]" for a in cmd_axes]
            + [f"Δ{a} [{_scale(a)[1]}]" for a in axes] + ["AP_p [mm]", "RP_l [mm]"])
    rows = []
    for p in acc.poses:
        cmd = list(p.commanded * 1e3) + (_degrees(p.commanded_rpy) if acc.orientation else [])
        err = list(p.mean_error * 1e3) + (_degrees(p.mean_error_rot) if acc.orientation else [])
        rows.append([p.pose, str(p.n)] + [f"{c:.2f}" for c in cmd] + [f"{e:+.4f}" for e in err]
                    + [f"{1e3 * p.ap_p:.4f}", f"{1e3 * p.rp_l:.4f}"])
    return head, rows


def _summary(acc: Accuracy, which: str) -> str:
    return (f"{LABEL[which]}: AP_p max {1e3 * acc.ap_p_max:.4f} mm, mean "
            f"{1e3 * acc.ap_p_mean:.4f} mm; RP_l max {1e3 * acc.rp_l_max:.4f} mm "
            f"({acc.n_measurements} measurements)")


def _sets(v: Verification):
    return [(k, a) for k, a in (("before", v.before), ("after", v.after)) if a is not None]


def _header(v: Verification) -> list[str]:
    out = [f"robot {v.robot}; targets {v.sources['targets']} ({len(v.after.poses)} poses, "
           f"{v.frame} frame); result {v.sources['result']}",
           f"attained: {v.sources['after']} (compensated commands)"
           + (f", {v.sources['before']} (nominal commands)" if v.before is not None else "")]
    return out + [_summary(a, k) for k, a in _sets(v)]


def _text_table(head, rows) -> list[str]:
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=False)]
    return ["  ".join(str(x).rjust(n) for x, n in zip(r, w, strict=False)) for r in [head, *rows]]


def render_text(v: Verification) -> str:
    L = ["Accuracy as commanded against attained (ISO 9283 style)", *_header(v), "",
         "Table III: mean error ± 3σ per axis, every measurement (improved by: 1 - 3σ after / "
         "3σ before)", *_text_table(*table_iii(v))]
    for k, a in _sets(v):
        L += ["", f"Table IV ({LABEL[k]}): commanded pose and mean error per axis (AP), "
              "AP_p and RP_l (ISO 9283) per pose", *_text_table(*table_iv(a))]
    L += [f"note: {n}" for n in v.notes]
    return "\n".join(L) + "\n"


def render_markdown(v: Verification, plot_paths: dict, base: Path) -> str:
    def md(head, rows):
        return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
            "| " + " | ".join(r) + " |" for r in rows]
    L = [f"# Verification: {v.robot}", "", *[f"- {x}" for x in _header(v)], "",
         "## Table III: mean error ± 3σ per axis", "", *md(*table_iii(v)), ""]
    for k, a in _sets(v):
        L += [f"## Table IV ({LABEL[k]})", "", *md(*table_iv(a)), ""]
    L += [f"![{name}]({os.path.relpath(p, base)})" for name, p in plot_paths.items()]
    L += [f"- note: {n}" for n in v.notes]
    return "\n".join(L) + "\n"


def render_html(v: Verification, pngs: dict) -> str:
    """The page, the plots ({name: PNG bytes}) embedded."""
    def tab(head, rows):
        h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
        body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                       for r in rows)
        return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"
    parts = [f"<h1>Verification: {html.escape(v.robot)}</h1>",
             "<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in _header(v)) + "</ul>",
             "<h2>Table III: mean error ± 3σ per axis</h2>", tab(*table_iii(v))]
    for k, a in _sets(v):
        parts += [f"<h2>Table IV ({LABEL[k]})</h2>", tab(*table_iv(a))]
    parts += [f'<figure><img alt="{n}" src="data:image/png;base64,'
              f'{base64.b64encode(png).decode()}"/><figcaption>{n}</figcaption></figure>'
              for n, png in pngs.items()]
    if v.notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in v.notes) + "</ul>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}"
             "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;"
             "padding:2px 6px;text-align:right}img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>kincal_pin verification: "
            f"{html.escape(v.robot)}</title><style>{style}</style></head><body>"
            + "\n".join(parts) + "</body></html>\n")


def axis_bars(v: Verification):
    """Per axis the mean error with its ± 3σ bar: one row of panels per set of commands
    (before, after: each on its own scale, as seed 004's Figs. 6 and 7), one panel per unit."""
    from ..view.plots import COLORS, figure
    groups = [[a for a in POSITION_AXES if a in v.after.axes],
              [a for a in ORIENTATION_AXES if a in v.after.axes]]
    groups = [g for g in groups if g]
    sets = _sets(v)
    fig = figure(figsize=(4.5 * len(groups), 2.8 * len(sets) + 0.6))
    axs = fig.subplots(len(sets), len(groups), squeeze=False)
    for row, (k, acc) in zip(axs, sets, strict=False):
        for ax, axes in zip(row, groups, strict=False):
            s, u = _scale(axes[0])
            x = np.arange(len(axes))
            ax.errorbar(x, [s * acc.axes[a].mean for a in axes],
                        yerr=[s * acc.axes[a].three_sigma for a in axes], fmt="o", capsize=5,
                        color=COLORS["nominal" if k == "before" else "calibrated"])
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xticks(x, axes)
            ax.set_xlim(-0.5, len(axes) - 0.5)
            ax.set_ylabel(f"mean ± 3σ [{u}]")
            ax.set_title(LABEL[k], fontsize="medium")
            ax.grid(alpha=0.3)
    fig.suptitle(f"error per axis, commanded against attained ({v.robot})")
    fig.tight_layout()
    return fig


def pose_bars(v: Verification):
    """AP_p and RP_l per pose, before and after (a log scale where they differ tenfold)."""
    from ..view.plots import COLORS, figure
    fig = figure(figsize=(max(9, 0.6 * len(v.after.poses) + 4), 3.8))
    axs = fig.subplots(1, 2)
    x = np.arange(len(v.after.poses))
    sets = _sets(v)
    w = 0.8 / len(sets)
    for ax, what in zip(axs, ("ap_p", "rp_l"), strict=False):
        values = []
        for i, (k, acc) in enumerate(sets):
            vals = [1e3 * getattr(p, what) for p in acc.poses]
            values += vals
            ax.bar(x + (i - (len(sets) - 1) / 2) * w, vals, w, label=LABEL[k],
                   color=COLORS["nominal" if k == "before" else "calibrated"])
        ax.set_xticks(x, [p.pose for p in v.after.poses], rotation=90 if len(x) > 20 else 0)
        ax.set_xlabel("pose")
        ax.set_ylabel(("AP_p" if what == "ap_p" else "RP_l") + " [mm]")
        if min(values) > 0 and max(values) > 10 * min(values):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize="small", loc="upper left", bbox_to_anchor=(0, -0.18), ncol=2)
    fig.suptitle("ISO 9283 accuracy (AP_p) and repeatability (RP_l) per pose")
    fig.tight_layout()
    return fig


PLOTS = {"verify_axes": axis_bars, "verify_poses": pose_bars}


def output_plan(outputs: list) -> dict:
    """{label: path} of every file the outputs write (a Markdown's plots beside it)."""
    plan = {}
    for o in outputs:
        p = Path(o)
        fmt = FORMATS.get(p.suffix.lower())
        if fmt is None:
            from ..errors import InvalidArgument
            raise InvalidArgument(f"-o {o}: the report's format is read from its suffix: "
                                  f"{', '.join(FORMATS)}")
        plan[f"-o {o}"] = p
        if fmt == "markdown":
            for name in PLOTS:
                plan[f"-o {o}: plot {name}"] = p.parent / f"{p.stem}_plots" / f"{name}.png"
    return plan


def write_reports(v: Verification, outputs: list, overwrite: bool = False,
                  protect=()) -> list[Path]:
    """Write the report in every format of ``outputs`` (by suffix). Every file is checked
    before anything is drawn and everything is rendered before the first is written."""
    from ..io.files import atomic_write_bytes, atomic_write_text, check_outputs
    from ..view.plots import png_bytes
    plan = output_plan(outputs)
    check_outputs(plan, protect, overwrite)
    if not outputs:
        return []
    drawn = any(FORMATS[Path(o).suffix.lower()] in ("html", "markdown") for o in outputs)
    pngs = {name: png_bytes(draw(v)) for name, draw in PLOTS.items()} if drawn else {}
    texts, files = {}, {}
    for o in outputs:
        p = Path(o)
        fmt = FORMATS[p.suffix.lower()]
        if fmt == "text":
            texts[p] = render_text(v)
        elif fmt == "json":
            texts[p] = json.dumps(v.to_dict(), indent=1) + "\n"
        elif fmt == "html":
            texts[p] = render_html(v, pngs)
        else:
            paths = {n: p.parent / f"{p.stem}_plots" / f"{n}.png" for n in PLOTS}
            files.update({path: pngs[n] for n, path in paths.items()})
            texts[p] = render_markdown(v, paths, p.parent)
    written = []
    for path, data in files.items():
        written.append(atomic_write_bytes(path, data, overwrite, protect))
    for path, text in texts.items():
        written.append(atomic_write_text(path, text, overwrite=overwrite, protect=protect))
    return written
