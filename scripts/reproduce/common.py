"""What the seed reproductions share: the report file (Markdown beside its plots, written
whole or not at all) and the verdict wording."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: where the reports go unless --out says otherwise
DOCS = ROOT / "docs" / "reproductions"

HOLDS, FAILS, UNTESTABLE = ("holds in simulation", "does not hold in simulation",
                            "cannot be tested without the real robot")


def verdict(claim: str, outcome: str, why: str) -> str:
    """One Markdown bullet: the paper's claim, our outcome, the measured reason."""
    return f"- **{claim}** — *{outcome}*: {why}"


def judged(claim: str, holds: bool | None, criterion: str, measured: str) -> str:
    """A verdict computed from figures: the outcome from ``holds`` (None: untestable), the
    criterion it was decided by written beside the measured figures."""
    outcome = UNTESTABLE if holds is None else HOLDS if holds else FAILS
    return verdict(claim, outcome, f"criterion: {criterion}; measured: {measured}")


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table; floats as they are given (format them before)."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def parser(doc: str, seeds: int, quick: str, swarm: tuple[int, int] | None = None):
    """The options every reproduction takes: --quick, --seeds, --scheduler, --out, and with
    ``swarm`` (population, generations) the global optimizer's budget."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"a small run (CI): {quick}")
    ap.add_argument("--seeds", type=int, default=seeds)
    if swarm is not None:
        ap.add_argument("--population", type=int, default=swarm[0])
        ap.add_argument("--generations", type=int, default=swarm[1])
    ap.add_argument("--scheduler", default="serial",
                    help="serial, local (a pool of processes on this machine) or a Dask "
                    "scheduler address")
    ap.add_argument("--out", type=Path, default=DOCS, help="folder of the report")
    return ap


def publish(out_dir: Path, name: str, text: str, figures: dict) -> Path:
    """Write the report (``write_report``), print it, and say where it went."""
    path = write_report(out_dir, name, text, figures)
    print(text)
    print(f"written: {path}", file=sys.stderr)
    return path


def write_report(out_dir: Path, name: str, text: str, figures: dict) -> Path:
    """Write ``<out_dir>/<name>.md`` and its figures {file name: matplotlib figure}; each
    file through a temporary name, so an interrupted run leaves the previous report whole."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for fname, fig in figures.items():
        tmp = out_dir / f".{fname}.partial.png"
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
        plt.close(fig)
        os.replace(tmp, out_dir / fname)
    path = out_dir / f"{name}.md"
    tmp = out_dir / f".{name}.md.partial"
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


def bars(title: str, labels: list[str], ours: list[float], paper: list[float | None], unit: str):
    """A grouped bar chart, ours beside the paper's (missing paper values left out)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 3.2))
    x = np.arange(len(labels))
    ax.bar(x - 0.2, ours, 0.4, label="ours (simulation)", color="#3b7dd8")
    pv = [np.nan if v is None else v for v in paper]
    ax.bar(x + 0.2, pv, 0.4, label="paper (real robot)", color="#d8893b")
    ax.set_xticks(x, labels, rotation=20)
    ax.set_ylabel(unit)
    ax.set_title(title)
    ax.legend()
    return fig
