"""The README's examples are real: the Python API example runs, and the user-controller example is the file."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def _block_after(heading: str, language: str) -> str:
    section = README[README.index(heading):]
    match = re.search(rf"```{language}\n(.*?)```", section, re.S)
    assert match, f"no {language} block after {heading}"
    return match.group(1)


def test_python_api_example_runs_and_prints_each_scenario() -> None:
    code = _block_after("## Python API", "python")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == ["afc", "tdc", "pd"]
    assert all("friction+torque" in line and "mm" in line for line in lines)


def test_user_controller_example_is_the_shipped_file() -> None:
    code = _block_after("### Your own controller", "python")
    assert code == (ROOT / "benchmarks" / "examples" / "critical_pd.py").read_text()
