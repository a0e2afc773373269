"""The library's messages go through ``logging`` and its progress through
``kincal_pin.progress``; the ``kincal`` command shows both (bars only on a terminal)."""

import fcntl
import logging
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
from pathlib import Path

import kincal_pin as kp
from kincal_pin import progress
from kincal_pin.cli import main
from kincal_pin.planning import plan
from kincal_pin.sensitivity import sensitivity
from kincal_pin.simulate import simulate

KINCAL = Path(sys.executable).with_name("kincal")  # the installed command


class Recorder:
    """A bar factory that writes down what the library asked of its bars."""

    def __init__(self):
        self.bars = []

    def __call__(self, desc, total, unit):
        rec = {"desc": desc, "total": total, "unit": unit, "steps": 0, "labels": [],
               "closed": False}
        self.bars.append(rec)

        class _Bar:
            def update(self, n=1):
                rec["steps"] += n

            def set_postfix_str(self, s="", refresh=True):
                rec["labels"].append(s)

            def close(self):
                rec["closed"] = True
        return _Bar()

    def named(self, prefix):
        return [b for b in self.bars if b["desc"].startswith(prefix)]


def test_calibrate_logs_its_stages_and_prints_nothing(cmm, caplog, capsys):
    """verbose=True: the stages at INFO on kincal_pin.calibrate, with their stage tag and
    elapsed time; verbose=False: the same at DEBUG, none at INFO; nothing on stdout/stderr
    either way (the package logger has only a NullHandler)."""
    sim = simulate(cmm, 20, {1: "tip"}, params="offsets", seed=1)
    with caplog.at_level(logging.DEBUG, logger="kincal_pin"):
        kp.calibrate(cmm, sim.measurements, params="offsets", verbose=True)
    info = [r for r in caplog.records if r.name == "kincal_pin.calibrate"]
    assert info and all(r.levelno == logging.INFO and r.kincal_stage == "kincal" for r in info)
    assert info[0].getMessage().startswith("20 poses, ")
    assert any("fitting the offsets model on all 20 poses" == r.getMessage() for r in info)
    times = [r.kincal_elapsed_s for r in info]
    assert times == sorted(times) and times[0] >= 0
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="kincal_pin"):
        kp.calibrate(cmm, sim.measurements, params="offsets")
    quiet = [r for r in caplog.records if r.name == "kincal_pin.calibrate"]
    assert [r.getMessage() for r in quiet] == [r.getMessage() for r in info]
    assert all(r.levelno == logging.DEBUG for r in quiet)
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
    assert [type(h) for h in logging.getLogger("kincal_pin").handlers] == [logging.NullHandler]


def test_plan_and_sensitivity_log_too(cmm, caplog, capsys):
    with caplog.at_level(logging.INFO, logger="kincal_pin"):
        plan(cmm, 6, {1: "tip"}, params="offsets", candidates=200, verbose=True, seed=0)
        sensitivity(cmm, "tip", params="offsets", samples=20, levels=2, verbose=True)
    by = {}
    for r in caplog.records:
        by.setdefault(r.name, []).append(r.getMessage())
    assert "sampling 200 candidates" in by["kincal_pin.planning"]
    assert by["kincal_pin.planning"][-1] == "done"
    assert by["kincal_pin.sensitivity"][-1] == "3 of 3 tasks done"  # one task per joint
    assert capsys.readouterr().err == ""


def test_the_library_reports_progress_to_the_bars_it_is_given(cmm):
    """Cross-validation: one step per candidate model, labelled with it; a global optimizer:
    one step per generation; planning: one per greedy pose; every bar closed. Without a
    factory the same calls draw nothing (the default)."""
    sim = simulate(cmm, 16, {1: "tip"}, params="offsets", seed=2)
    rec = Recorder()
    with progress.shown(rec):
        res = kp.calibrate(cmm, sim.measurements, params="auto", folds=4)
        kp.calibrate(cmm, sim.measurements, params="offsets", solver="pso",
                     solver_options={"population": 8, "generations": 5})
        plan(cmm, 5, {1: "tip"}, params="offsets", candidates=100, seed=0, exchange_passes=1)
    (cv,) = rec.named("cross-validation")
    scored = [s.kind for s in res.selection.scores]
    assert cv["total"] == len(scored) == cv["steps"] and cv["labels"] == scored
    (swarm,) = rec.named("pso generations")
    assert swarm["total"] == swarm["steps"] == 5
    (greedy,) = rec.named("greedy D-optimal poses")
    assert greedy["total"] == greedy["steps"] == 5
    assert all(b["closed"] for b in rec.bars)
    assert progress._FACTORY.get() is None  # the block's factory is gone after it


def test_run_tasks_counts_its_tasks_on_a_bar():
    from kincal_pin.parallel import run_tasks
    rec = Recorder()
    with progress.shown(rec):
        assert run_tasks(abs, [-1, -2, -3], scheduler="serial", desc="squares") == [1, 2, 3]
    assert rec.bars == [{"desc": "squares", "total": 3, "unit": "task", "steps": 3,
                         "labels": [], "closed": True}]


def test_the_cli_prints_the_messages_as_lines_and_takes_its_handler_away(capsys):
    """What the command shows in a pipe: the stage lines as before issue 23, no bar."""
    assert main(["sensitivity", "cmm3dof", "--marker", "tip", "--params", "offsets",
                 "-M", "20"]) == 0
    err = capsys.readouterr().err
    assert err.splitlines() == [f"[sensitivity] {k} of 3 tasks done" for k in (1, 2, 3)]
    pkg = logging.getLogger("kincal_pin")
    assert [type(h) for h in pkg.handlers] == [logging.NullHandler]
    assert pkg.level == logging.NOTSET
    assert main(["sensitivity", "cmm3dof", "--marker", "tip", "--params", "offsets", "-M", "20",
                 "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def _kincal_output(args, terminal: bool) -> str:
    """stderr and stdout of the installed ``kincal`` with ``args``, on a pseudo-terminal or
    on a pipe."""
    env = dict(os.environ, COLUMNS="100", TERM="xterm")
    if not terminal:
        p = subprocess.run([str(KINCAL), *args], capture_output=True, text=True, env=env,
                           timeout=120)
        assert p.returncode == 0, p.stderr
        return p.stderr + p.stdout
    master, slave = pty.openpty()
    # a terminal of 100 columns (a new pseudo-terminal has 0, where tqdm draws an empty line)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    p = subprocess.Popen([str(KINCAL), *args], stdin=slave, stdout=slave, stderr=slave,
                         env=env, close_fds=True)
    os.close(slave)
    chunks = []
    while True:
        ready, _, _ = select.select([master], [], [], 120)
        if not ready:
            p.kill()
            raise AssertionError("kincal on a terminal said nothing for 120 s")
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert p.wait(timeout=60) == 0
    return b"".join(chunks).decode(errors="replace")


def test_bars_on_a_terminal_and_none_in_a_pipe():
    """The Monte Carlo bar (tqdm's "n/total [time, rate]" and its name) is drawn on a
    pseudo-terminal; in a pipe the same run writes the message lines only."""
    args = ["sensitivity", "hybrid5dof", "--marker", "tool", "-M", "20"]
    bar = re.compile(r"Monte Carlo sensitivity:\s+\d+%\|.*\| *\d+/36 \[")
    tty = _kincal_output(args, terminal=True)
    piped = _kincal_output(args, terminal=False)
    assert bar.search(tty), tty[-2000:]
    assert "[sensitivity] 36 of 36 tasks done" in tty
    assert not bar.search(piped) and "Monte Carlo sensitivity:" not in piped and "\r" not in piped
    assert "[sensitivity] 36 of 36 tasks done" in piped
    lines = [f"[sensitivity] {k} of 36 tasks done" for k in range(3, 37, 3)]
    assert [x for x in piped.splitlines() if x.startswith("[sensitivity]")] == lines
