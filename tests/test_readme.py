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


def test_every_name_the_package_exports_resolves_and_is_in_its_table() -> None:
    import afc_mujoco

    for name in afc_mujoco.__all__:
        assert getattr(afc_mujoco, name) is not None
        assert name == "__version__" or re.search(rf"`{name}[`(]", afc_mujoco.__doc__), name
    assert set(afc_mujoco.__all__) <= set(dir(afc_mujoco))  # tab completion offers them (it did not: lazy names)


def test_user_controller_example_is_the_shipped_file() -> None:
    code = _block_after("### Your own controller", "python")
    assert code == (ROOT / "benchmarks" / "examples" / "critical_pd.py").read_text()


def test_user_controller_example_runs_in_bench_run_and_sweep(run_cli, tmp_path: Path) -> None:
    reference = f"{ROOT / 'benchmarks' / 'examples' / 'critical_pd.py'}:CriticalPD"
    short = ["--duration", "0.3", "--no-record"]
    assert run_cli("run", *short, "--controller", reference, "-p", "critical_pd.kp=900", "--out",
                   str(tmp_path / "run"))[0] == 0
    assert run_cli("bench", *short, "--controllers", f"afc,{reference}", "--out", str(tmp_path / "bench"))[0] == 0
    code, _, err = run_cli("sweep", "-p", f"controller={reference}", "-p", "critical_pd.kp=300,900", "-p",
                           "duration_s=0.3", "--workers", "1", "--no-figures", "--out", str(tmp_path / "sweep"))
    assert code == 0, err
    import json
    cases = json.loads((tmp_path / "bench" / "results.json").read_text())["cases"]
    assert {c["controller"] for c in cases} == {"afc", "critical_pd"}
    rows = json.loads((tmp_path / "sweep" / "results.json").read_text())["scenarios"]
    assert [r["parameters"]["gains"]["kp"] for r in rows] == [300.0, 900.0]



def test_user_controller_example_is_recorded_as_a_built_in_one_is(tmp_path: Path) -> None:
    """The README's `run` of the example with its recording (the default) in a new process, as a user runs it:
    the recording process loads the user's controller before it unpickles the scenarios that name it (until
    2026-12-25 it could not, and ended with exit code 0: the README's own example failed)."""
    reference = f"{ROOT / 'benchmarks' / 'examples' / 'critical_pd.py'}:CriticalPD"
    done = subprocess.run([sys.executable, "-m", "afc_mujoco", "run", "--duration", "0.3", "--controller", reference,
                           "--disturbance", "torque", "-p", "critical_pd.kp=900", "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    from afc_mujoco.recording import RECORDING_FILE, read_recording

    contents = read_recording(tmp_path / "run" / RECORDING_FILE)
    import json

    case = json.loads((tmp_path / "run" / "results.json").read_text())["cases"][0]
    assert contents.info["/critical_pd/torque"]["mean_error_m"] == case["mean_error_m"] > 0

def test_bring_your_own_arm_example_is_a_complete_file_that_runs(run_cli, tmp_path: Path) -> None:
    arm = tmp_path / "my_arm.xml"
    arm.write_text(_block_after("### Bring your own arm", "xml"))
    code, out, err = run_cli("run", "--arm", str(arm), "--controller", "pd", "--duration", "1", "--no-record",
                             "--out", str(tmp_path / "out"))
    assert code == 0, err
    assert "stable" in out
    code, out, _ = run_cli("critical-c", "--arm", str(arm))
    assert code == 0 and "stable for c < 0.706" in out  # as the README says, next to the file
    code, out, _ = run_cli("run", "--arm", str(arm), "-p", "afc.c=0.6", "--duration", "1", "--no-record",
                           "--out", str(tmp_path / "afc"))
    assert code == 0 and "UNSTABLE" not in out
