"""The calibration report, HTML (self-contained: plots embedded, opens with no server) and
Markdown (plots as files beside it). Every figure shown is read from the result dict; each
numeric cell of the HTML carries the exact SI value it shows (``data-value``)."""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path

import numpy as np

from ..io.files import atomic_write_text
from .plots import all_figures, png_bytes, save_figures

MODELS = ("nominal", "frames", "calibrated")
STATS = ("rms", "mean", "max", "std")



def _condition(ida: dict) -> str:
    """The condition number as the report prints it (null: no identifiable parameter)."""
    c = ida["condition_number"]
    return "infinite (no identifiable parameter)" if c is None else f"{c:.3g}"

def _mm(v):
    return f"{1e3 * v:.4f}"


def _deg(v):
    return f"{np.rad2deg(v):.4f}"


def _cell(value, fmt, key=None) -> str:
    if value is None:
        return "<td>–</td>"
    k = f' data-key="{html.escape(key)}"' if key else ""
    return f'<td data-value="{value!r}"{k}>{fmt(value)}</td>'


def metric_rows(d: dict):
    """(split, model, quantity, {stat: value}) for every figure in the result."""
    for split in ("train", "validation"):
        for m in MODELS:
            fig = d["metrics"][m].get(split)
            if not fig:
                continue
            if fig.get("position_m"):
                yield split, m, "position_m", fig["position_m"]["norm"]
            if fig.get("orientation_rad"):
                yield split, m, "orientation_rad", fig["orientation_rad"]["norm"]


def _unit_fmt(unit: str):
    """(formatter, label) of a parameter's values in the report."""
    if unit == "m":
        return _mm, "mm"
    if unit == "rad":
        return _deg, "deg"
    from ..parameters.base import display
    scale, label = display(unit)
    return (lambda v: f"{v * scale:.4f}"), label


def _section(title, body):
    return f"<h2>{html.escape(title)}</h2>\n{body}\n"


def _table(head, rows):
    h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def render_html(d: dict, figures: dict | None = None) -> str:
    figures = all_figures(d) if figures is None else figures
    ida = d["identifiability"]
    parts = [f"<h1>Calibration report: {html.escape(d['robot']['name'])}</h1>"]
    marks = ", ".join(f"{m['index']} on {m['link']} ({'pose' if m['orientation'] else 'position'})"
                      for m in d["markers"])
    parts.append(_section("Data", (
        f"<p>robot <code>{html.escape(str(d['robot']['source']))}</code>; "
        f"{d['n_train_poses']} training poses, {d['n_validation_poses']} validation poses; "
        f"markers: {html.escape(marks)}.</p><p>weights: σ position "
        f"{_mm(d['sigmas']['position_m'])} mm"
        + (f", σ orientation {_deg(d['sigmas']['orientation_rad'])}°"
           if any(m['orientation'] for m in d['markers']) else " (no orientation measured)")
        + " (" + ("estimated from the residuals" if d["sigmas"]["estimated_from_residuals"]
                  else "given") + ")</p>")))
    if d.get("diagnostics"):
        parts.append(_section("Diagnostics: check before using this result", "<ul>" + "".join(
            f"<li class='diag'><b>{html.escape(x.get('code', ''))}</b>: "
            f"{html.escape(x['message'])}</li>"
            for x in d["diagnostics"]) + "</ul>"))
    if d.get("selection"):
        sel = d["selection"]
        rows = []
        for c in sel["candidates"]:
            chosen = " (chosen)" if c["kind"] == sel["chosen"] else ""
            if c["score"] is None:
                rows.append(f"<tr><td>{c['kind']}</td><td colspan=5>not fitted: "
                            f"{html.escape(c['note'])}</td></tr>")
                continue
            rows.append(f"<tr><td>{c['kind']}{chosen}</td><td>{c['n_parameters']}</td>"
                        f"<td>{c['n_identifiable']}</td>"
                        + _cell(c["score"], lambda v: f"{v:.4g}", f"selection.{c['kind']}.score")
                        + _cell(c["position_rms_m"], _mm, f"selection.{c['kind']}.position_rms_m")
                        + _cell(c["orientation_rms_rad"], _deg,
                                f"selection.{c['kind']}.orientation_rms_rad")
                        + "</tr>")
        parts.append(_section(f"Model choice ({sel['scheme']})", _table(
            ["model", "parameters", "identifiable", "held-out score", "position RMS [mm]",
             "orientation RMS [deg]"], rows) + f"<p>chosen: <b>{sel['chosen']}</b>"
            + (f"; tie between {', '.join(sel['tie'])} (within 1 % of the best score)"
               if len(sel.get("tie", [])) > 1 else "")
            + (f". Rule: {html.escape(sel['rule'])}" if sel.get("rule") else "") + "</p>"))
    drops = "".join(
        f"<li><code>{html.escape(x['name'])}</code>: " + (
            "no effect on these measurements" if x["reason"] == "no effect" else
            "combined with " + ", ".join(f"<code>{html.escape(n)}</code> ({c:+.3g})"
                                         for n, c in x["combined_with"][:4]))
        + "</li>" for x in ida["dropped"])
    parts.append(_section("Identifiability", (
        f"<p>model <b>{d['params']}</b>: {ida['n_requested']} parameters requested, "
        f"<span data-key='identifiability.rank' data-value='{ida['rank']}'>{ida['rank']}</span> "
        f"identifiable, condition number {_condition(ida)}.</p>"
        + (("<p>not identifiable (held at their minimum-norm share, which fitted the "
            f"training poses better by {ida.get('representation_gain', 0.0):.1f} chi-square "
            "than holding them at nominal):</p>"
            if ida.get("representation") == "minimum-norm" else
            "<p>not identifiable (fixed at nominal, their effect carried by others):</p>")
           + f"<ul>{drops}</ul>" if drops else ""))))
    rows = []
    for split, m, q, st in metric_rows(d):
        fmt = _mm if q == "position_m" else _deg
        unit = "mm" if q == "position_m" else "deg"
        rows.append(f"<tr><td>{split}</td><td>{m}</td><td>{q.split('_')[0]} [{unit}]</td>"
                    + "".join(_cell(st[s], fmt, f"metrics.{m}.{split}.{q}.norm.{s}") for s in STATS)
                    + "</tr>")
    parts.append(_section("Accuracy (ISO 9283 style)", _table(
        ["data", "model", "quantity", "RMS", "mean", "max", "std"], rows)
        + "<p><i>nominal</i>: nominal geometry, closed-form frames; <i>frames</i>: nominal "
          "geometry, fitted frames (the fair before); <i>calibrated</i>: the identified "
          "model.</p>"))
    rows = []
    for p in d["parameters"]:
        if (not p["identifiable"] and not p["value"]) or p["group"] == "frames":
            continue  # (a minimum-norm share is listed)
        fmt, unit = _unit_fmt(p["unit"])
        rows.append(f"<tr><td><code>{html.escape(p['name'])}</code></td>"
                    + _cell(p["value"], fmt, f"parameters.{p['name']}.value")
                    + _cell(p["std"], fmt, f"parameters.{p['name']}.std") + f"<td>{unit}</td></tr>")
    unc = d.get("uncertainty") or {"ok": True}
    warn = ("" if unc["ok"] else
            f"<p><b>No standard errors:</b> the covariance is not to be trusted: "
            f"{html.escape(unc['problem'])}.</p>")
    parts.append(_section("Identified parameters",
                          warn + _table(["parameter", "value", "standard error", "unit"], rows)))
    B = d["base_in_sensor"]
    frames = [f"<p>base in sensor frame: xyz {np.round(B['xyz_m'], 6).tolist()} m, rpy "
              f"{np.round(B['rpy_rad'], 6).tolist()} rad</p>"]
    for k, M in d["marker_on_link"].items():
        frames.append(f"<p>marker {k} on its link: xyz {np.round(M['xyz_m'], 6).tolist()} m, rpy "
                      f"{np.round(M['rpy_rad'], 6).tolist()} rad</p>")
    parts.append(_section("Frames", "".join(frames)))
    if d["correlations"]:
        rows = [f"<tr><td><code>{a}</code></td><td><code>{b}</code></td><td>{r:+.3f}</td></tr>"
                for a, b, r in d["correlations"][:15]]
        parts.append(_section("Strongly correlated pairs", _table(["a", "b", "ρ"], rows)))
    imgs = "".join(
        f'<figure><img alt="{name}" src="data:image/png;base64,'
        f'{base64.b64encode(png_bytes(fig)).decode()}"/><figcaption>{name}</figcaption></figure>'
        for name, fig in figures.items())
    parts.append(_section("Plots", imgs))
    s = d["solver"]
    parts.append(f"<p>solver: {'converged' if s['converged'] else 'NOT converged'} "
                 f"(final fit: {s['nfev']} evaluations): {html.escape(s['message'])}"
                 + (f"; the whole calibration: {s['total_residual_evaluations']} residual "
                    f"evaluations in {s['total_wall_time_s']:.2f} s"
                    if "total_residual_evaluations" in s else "") + "</p>")
    if d["notes"]:
        parts.append(_section("Notes", "<ul>" + "".join(f"<li>{html.escape(n)}</li>"
                                                        for n in d["notes"]) + "</ul>"))
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto;padding:1em}"
             "table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;"
             "padding:2px 8px;text-align:right}td:first-child,th:first-child{text-align:left}"
             "img{max-width:100%}figure{margin:1em 0}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>kincal_pin report: "
            f"{html.escape(d['robot']['name'])}</title><style>{style}</style></head><body>"
            + "\n".join(parts) + "</body></html>\n")


def render_markdown(d: dict, plot_paths: dict, base: Path) -> str:
    ida = d["identifiability"]
    L = [f"# Calibration report: {d['robot']['name']}", "",
         f"{d['n_train_poses']} training poses, {d['n_validation_poses']} validation poses; model "
         f"**{d['params']}**: {ida['n_requested']} parameters requested, {ida['rank']} "
         "identifiable, "
         f"condition number {_condition(ida)}.", ""]
    if d.get("diagnostics"):
        L += ["## Diagnostics: check before using this result", ""]
        L += [f"- **{x.get('code', '')}**: {x['message']}" for x in d["diagnostics"]] + [""]
    if d.get("selection"):
        sel = d["selection"]
        L += [f"## Model choice ({sel['scheme']})", "",
              "| model | parameters | identifiable | held-out score | position RMS [mm] "
              "| orientation RMS [deg] |",
              "|---|---|---|---|---|---|"]
        for c in sel["candidates"]:
            if c["score"] is None:
                L.append(f"| {c['kind']} | not fitted: {c['note']} | | | | |")
                continue
            ori = "–" if c["orientation_rms_rad"] is None else _deg(c["orientation_rms_rad"])
            star = " (chosen)" if c["kind"] == sel["chosen"] else ""
            L.append(f"| {c['kind']}{star} | {c['n_parameters']} | {c['n_identifiable']} | "
                     f"{c['score']:.4g} | {_mm(c['position_rms_m'])} | {ori} |")
        L.append("")
    if ida["dropped"]:
        L += ["## Not identifiable", ""]
        if ida.get("representation") == "minimum-norm":
            L += ["Held at their minimum-norm share (listed with the identified parameters), "
                  f"which fitted the training poses better by "
                  f"{ida.get('representation_gain', 0.0):.1f} chi-square than holding them "
                  "at nominal.", ""]
        for x in ida["dropped"]:
            why = ("no effect" if x["reason"] == "no effect" else "combined with " +
                   ", ".join(f"`{n}` ({c:+.3g})" for n, c in x["combined_with"][:4]))
            L.append(f"- `{x['name']}`: {why}")
        L.append("")
    L += ["## Accuracy", "", "| data | model | quantity | RMS | mean | max | std |",
          "|---|---|---|---|---|---|---|"]
    for split, m, q, st in metric_rows(d):
        fmt, unit = (_mm, "mm") if q == "position_m" else (_deg, "deg")
        L.append(f"| {split} | {m} | {q.split('_')[0]} [{unit}] | "
                 + " | ".join(fmt(st[s]) for s in STATS) + " |")
    L += ["", "## Identified parameters", ""]
    unc = d.get("uncertainty") or {"ok": True}
    if not unc["ok"]:
        L += [f"No standard errors: the covariance is not to be trusted: {unc['problem']}.", ""]
    L += ["| parameter | value | standard error | unit |", "|---|---|---|---|"]
    for p in d["parameters"]:
        if (p["identifiable"] or p["value"]) and p["group"] != "frames":
            fmt, unit = _unit_fmt(p["unit"])
            err = "–" if p["std"] is None else fmt(p["std"])
            share = "" if p["identifiable"] else " (share)"
            L.append(f"| `{p['name']}`{share} | {fmt(p['value'])} | {err} | {unit} |")
    L += ["", "## Plots", ""]
    for name, paths in plot_paths.items():
        L.append(f"![{name}]({os.path.relpath(paths['png'], base)})")
    return "\n".join(L) + "\n"


def write_report(d: dict, out: str | os.PathLike, markdown: str | os.PathLike | None = None,
                 overwrite: bool = False, protect=()) -> list[Path]:
    """Write the HTML report (and the Markdown one with its plot files beside it).

    Nothing is replaced without ``overwrite``; ``protect`` (the inputs) never is."""
    from ..io.files import check_outputs
    from .plots import figure_paths
    outputs = {"report": out, "markdown": markdown}
    if markdown:  # every file, the Markdown's plots too, checked before the first is written
        md = Path(markdown)
        for by_fmt in figure_paths(d, md.parent / f"{md.stem}_plots").values():
            outputs.update({f"markdown plot {p.name}": p for p in by_fmt.values()})
    check_outputs(outputs, protect, overwrite)
    written = [atomic_write_text(out, render_html(d), overwrite=overwrite, protect=protect)]
    if markdown:
        plots = save_figures(d, md.parent / f"{md.stem}_plots", overwrite=overwrite,
                             protect=protect)
        written.append(atomic_write_text(md, render_markdown(d, plots, md.parent),
                                         overwrite=overwrite, protect=protect))
    return written
