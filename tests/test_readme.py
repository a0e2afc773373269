"""The README's promises: its two commands, and its Python example runs as written."""

import re
from pathlib import Path

import kincal_pin as kp

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_the_two_commands_and_ci_runs_the_test_one():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert README.lstrip().startswith("# kincal_pin\n\n```bash")
    assert [line.split("#")[0].strip() for line in block] == ["python3 scripts/dev.py demo",
                                                        "python3 scripts/dev.py test"]
    assert "python3 scripts/dev.py test" in (ROOT / ".ci" / "run").read_text()


def test_readme_python_example(tmp_path, monkeypatch, ur10):
    sim = kp.simulate(ur10, 40, {1: "wrist_3_link"}, seed=0)
    kp.write_csv(sim.measurements, tmp_path / "calibration.csv")
    code = re.search(r"## In Python\n\n```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["res"].params in kp.CANDIDATES
    assert (tmp_path / "result.json").exists() and (tmp_path / "ur10_calibrated.urdf").exists()
