"""Seeing the result: report numbers equal the JSON, plots are written, the meshcat scene
renders in a real headless browser and shows the residuals, the live server is local."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

import kincal_pin as kp
from kincal_pin.view.browser import find_chromium, screenshot
from kincal_pin.view.data import ResultData
from kincal_pin.view.plots import save_figures
from kincal_pin.view.report import render_html, write_report
from kincal_pin.view.scene import show, static_html, stop

needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                    reason="no Chromium on this machine (.ci/run installs "
                                           "Debian's)")


@pytest.fixture(scope="module")
def results(tmp_path_factory, request):
    out = {}
    tmp = tmp_path_factory.mktemp("results")
    for name, link, ori in (("ur10", "tool0", True), ("cmm3dof", "tip", False)):
        robot = kp.load_robot(name)
        sim = kp.simulate(robot, 30, {1: link}, orientation=ori, seed=0)
        val = kp.simulate(robot, 20, {1: link}, orientation=ori, seed=1, errors=sim.truth,
                          base=sim.base, marker_placements=sim.markers)
        res = kp.calibrate(robot, sim.measurements, params="auto", validation=val.measurements)
        path = res.to_json(tmp / f"{name}.json")
        out[name] = (res, path)
    return out


def _lookup(d, key):
    parts = key.split(".")
    if parts[0] == "parameters":
        row = next(p for p in d["parameters"] if p["name"] == ".".join(parts[1:-1]))
        return row[parts[-1]]
    if parts[0] == "selection":
        return next(c for c in d["selection"]["candidates"] if c["kind"] == parts[1])[parts[2]]
    v = d
    for p in parts:
        v = v[p]
    return v


def test_report_numbers_equal_result_json(results):
    res, path = results["ur10"]
    d = json.loads(Path(path).read_text())
    page = render_html(d, figures={})
    cells = re.findall(r'data-value="([^"]+)" data-key="([^"]+)">([^<]*)<', page)
    assert len(cells) > 40
    keys = {k for _, k, _ in cells}
    assert "metrics.calibrated.validation.position_m.norm.rms" in keys
    assert "selection.full.position_rms_m" in keys or "selection.mdh.position_rms_m" in keys
    for value, key, shown in cells:
        truth = _lookup(d, key)
        assert float(value) == truth, key
        unit_deg = "orientation" in key or (
            key.startswith("parameters.")
            and next(p for p in d["parameters"]
                     if key.startswith("parameters." + p["name"] + "."))["unit"] == "rad")
        if "score" in key:
            expect = f"{truth:.4g}"
        else:
            expect = f"{np.rad2deg(truth):.4f}" if unit_deg else f"{1e3 * truth:.4f}"
        assert shown == expect, key
    assert f"{d['identifiability']['rank']}</span> identifiable" in page


def test_report_files_and_plots(results, tmp_path):
    res, path = results["cmm3dof"]
    d = json.loads(Path(path).read_text())
    html_out, md_out = tmp_path / "r.html", tmp_path / "md" / "r.md"
    write_report(d, html_out, markdown=md_out)
    page = html_out.read_text()
    # 4 plots per split x 2, the model's uncertainty per pose, convergence
    assert page.count("data:image/png;base64,") >= 10
    md = md_out.read_text()
    assert "| train | calibrated | position [mm] |" in md
    assert "![spatial_map_train](r_plots/spatial_map_train.png)" in md
    plots = save_figures(d, tmp_path / "p")
    for name in ("per_pose_train", "boxes_validation", "histograms_train", "spatial_map_validation",
                 "uncertainty", "convergence"):
        assert plots[name]["png"].stat().st_size > 5000
        assert plots[name]["svg"].read_text().startswith("<?xml")
    from kincal_pin.view.plots import uncertainty
    drawn = {ln.get_label(): ln.get_ydata() for ln in uncertainty(d).axes[0].lines}
    for split, label in (("train", "training poses, each left out"),
                         ("validation", "validation poses")):  # the result file's figures
        np.testing.assert_array_equal(drawn[label],
                                      d["metrics"]["calibrated"][f"{split}_uncertainty"])
    with pytest.raises(kp.KincalError, match="exists"):
        write_report(d, html_out)


def test_result_data_reproduces_stored_figures(results):
    res, path = results["ur10"]
    data = ResultData.from_json(path)
    for split in ("train", "validation"):
        for model, key in (("calibrated", "calibrated"), ("nominal", "frames")):
            e = data.errors(split, model)
            dp = np.vstack([v[0] for v in e.values()])
            rms = np.sqrt(np.mean(np.sum(dp ** 2, axis=1)))
            assert np.isclose(rms, data.d["metrics"][key][split]["position_m"]["norm"]["rms"],
                              rtol=1e-9)


def _pixels(png):
    import matplotlib.image as mpimg
    return mpimg.imread(str(png))[..., :3]


@needs_chromium
@pytest.mark.parametrize("name", ["ur10", "cmm3dof"])
def test_scene_renders_in_headless_browser(results, tmp_path, name):
    res, path = results[name]
    data = ResultData.from_json(path)
    shots = {}
    for resid in (True, False):
        page = tmp_path / f"{resid}.html"
        page.write_text(static_html(data, residuals=resid))
        shots[resid] = _pixels(screenshot(page, tmp_path / f"{resid}.png", size=(900, 600)))
    img = shots[True]
    background = np.median(img.reshape(-1, 3), axis=0)
    # not blank: many pixels differ from the background, with real structure
    assert np.mean(np.abs(img - img.mean(axis=(0, 1))).sum(axis=2) > 0.1) > 0.01
    assert img.std() > 0.05, background
    # the residual vectors are visible: the two pictures differ in a measurable area
    diff = np.abs(shots[True] - shots[False]).sum(axis=2) > 0.05
    assert diff.mean() > 1e-4 and diff.sum() > 50


@needs_chromium
def test_report_opens_in_browser(results, tmp_path):
    res, path = results["ur10"]
    out = tmp_path / "report.html"
    write_report(json.loads(Path(path).read_text()), out)
    img = _pixels(screenshot(out, tmp_path / "report.png", size=(1000, 1400)))
    assert img.std() > 0.05  # text, tables and plots drawn, not an empty page


def test_live_viewer_binds_localhost_and_stops(results):
    res, _ = results["cmm3dof"]
    vis, url, legend = show(res)
    try:
        assert url.startswith("http://127.0.0.1:")
        proc = vis.window.server_proc
        assert proc.poll() is None
        assert legend.scale_calibrated > legend.scale_nominal > 0
    finally:
        stop(vis)
    assert proc.poll() is not None


def test_view_cli_static_and_errors(results, tmp_path, capsys):
    from kincal_pin.cli import main
    _, path = results["cmm3dof"]
    out = tmp_path / "scene.html"
    assert main(["view", str(path), "--static", str(out)]) == 0
    text = out.read_text()
    assert "kincal-legend" in text and "residuals, calibrated: x" in text
    assert main(["view", str(path), "--static", str(out)]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["view", str(bad), "--static", str(tmp_path / "x.html")]) == 2
    assert "not a valid kincal result file: key 'schema_version' missing" in capsys.readouterr().err


@needs_chromium
def test_closed_loop_robot_drawn_with_its_loops(tmp_path):
    """hybrid5dof drawn from its kinematics with loops closed; the loop markers show."""
    from kincal_pin.view.scene import robot_static_html
    robot = kp.load_robot("hybrid5dof")
    shots = {}
    for loops in (True, False):
        page = tmp_path / f"{loops}.html"
        page.write_text(robot_static_html(robot, [0.3, 0.4, 0.9, 0.2, 0.6], loops=loops))
        shots[loops] = _pixels(screenshot(page, tmp_path / f"{loops}.png", size=(900, 600)))
    assert shots[True].std() > 0.05
    diff = np.abs(shots[True] - shots[False]).sum(axis=2) > 0.05
    assert diff.sum() > 50
    assert "largest closure residual" in (tmp_path / "True.html").read_text()


def test_live_cli_viewer_stops_its_server_on_sigterm(results):
    """`kincal view RESULT.json` serves on 127.0.0.1; when the command is terminated, the
    meshcat server it started is gone too."""
    import subprocess
    import sys
    import time
    import urllib.request

    _, path = results["cmm3dof"]
    proc = subprocess.Popen([sys.executable, "-P", "-m", "kincal_pin.cli", "view", str(path)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = None
        t0 = time.time()
        while time.time() - t0 < 60:
            line = proc.stdout.readline()
            if line.startswith("meshcat viewer: "):
                url = line.split()[2]
                break
        assert url and url.startswith("http://127.0.0.1:")
        assert urllib.request.urlopen(url, timeout=10).status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    time.sleep(0.5)
    with pytest.raises(OSError):
        urllib.request.urlopen(url, timeout=5)


def test_report_checks_every_output_before_writing_the_first(results, tmp_path, capsys):
    """`report` wrote the HTML and then refused the Markdown's plots (or its folder)."""
    from kincal_pin.cli import main
    res, path = results["cmm3dof"]
    d = json.loads(Path(path).read_text())
    html_out, md_out = tmp_path / "r.html", tmp_path / "r.md"
    (tmp_path / "r_plots").mkdir()
    (tmp_path / "r_plots" / "convergence.svg").write_text("an earlier run's")
    with pytest.raises(kp.KincalError, match="convergence.svg: exists"):
        write_report(d, html_out, markdown=md_out)
    assert not html_out.exists() and not md_out.exists()
    assert main(["report", str(path), "-o", str(html_out), "--markdown", "/sys/kincal-r.md"]) == 2
    err = capsys.readouterr().err
    assert err.count("kincal: error:") == 1 and "cannot write" in err
    assert not html_out.exists()
