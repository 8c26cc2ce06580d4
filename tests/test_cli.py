"""The command line as a user meets it: files written, exit codes, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from afc_mujoco.kernel.law import HAVE_NUMBA, engine
from afc_mujoco.paper.table import TABLE_1_MEAN_ERROR_M

SHORT = ["--duration", "1.0", "--no-record"]
ERROR = "afc-mujoco: error: "


def test_bench_writes_every_case_with_paper_values(run_cli, tmp_path: Path) -> None:
    code, out, _ = run_cli("bench", *SHORT, "--out", str(tmp_path))
    assert code == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["versions"]) == {"afc_mujoco", "mujoco"}
    cases = {(c["controller"], c["disturbance"]): c for c in results["cases"]}
    assert set(cases) == set(TABLE_1_MEAN_ERROR_M)
    for key, case in cases.items():
        assert case["paper_mean_error_m"] == TABLE_1_MEAN_ERROR_M[key]
        assert case["stable"] is True
        assert 0 < case["mean_error_m"] <= case["rms_error_m"] <= case["max_error_m"]
        assert case["parameters"]["simulation"]["duration_s"] == 1.0
    timings = json.loads((tmp_path / "timings.json").read_text())
    assert timings["arm_steps_per_s"] == timings["arm_steps"] / (timings["wall_time_s"] - timings["compile_s"])
    asked = engine()
    assert timings["engine"] == ({"auto": "compiled" if HAVE_NUMBA else "numpy"}.get(asked, asked))  # (not said)
    assert "wall" not in (tmp_path / "results.json").read_text()
    for case in ("none", "torque", "spring", "harmonic"):
        assert case in out


def test_identical_runs_give_byte_identical_results(run_cli, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert run_cli("bench", *SHORT, "--out", str(tmp_path / name))[0] == 0
    assert (tmp_path / "a" / "results.json").read_bytes() == (tmp_path / "b" / "results.json").read_bytes()


def test_options_reach_the_scenarios(run_cli, tmp_path: Path) -> None:
    args = ["bench", *SHORT, "-p", "afc.c=0.6", "-p", "kc=0.9", "--timestep", "0.002", "--integrator",
            "euler", "-p", "afc.feedforward=true", "--out", str(tmp_path)]
    assert run_cli(*args)[0] == 0
    afc = json.loads((tmp_path / "results.json").read_text())["cases"][0]["parameters"]
    assert afc["gains"]["c"] == 0.6 and afc["gains"]["kc"] == 0.9 and afc["gains"]["feedforward"] is True
    assert afc["simulation"] == {"timestep_s": 0.002, "integrator": "euler", "duration_s": 1.0, "control_substeps": 1,
                                 "gravity_m_s2": [0.0, 0.0, -9.81]}


def test_check_passes_at_paper_settings_and_fails_when_afc_is_unstable(run_cli, tmp_path: Path) -> None:
    assert run_cli("bench", *SHORT, "--check", "--out", str(tmp_path / "ok"))[0] == 0
    code, out, _ = run_cli("bench", *SHORT, "--check", "-p", "afc.c=1.5",
                          "--out", str(tmp_path / "bad"))
    assert code == 1
    assert "FAIL" in out and "UNSTABLE" in out
    text = (tmp_path / "bad" / "results.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    cases = json.loads(text)["cases"]
    unstable = [c for c in cases if not c["stable"]]
    assert unstable and all(c["controller"] == "afc" and c["mean_error_m"] is None for c in unstable)
    assert all(c["stable"] and c["mean_error_m"] > 0 for c in cases if c["controller"] == "pd")


@pytest.mark.parametrize(("args", "judged"), [
    (["--controllers", "afc"], 4), (["--controllers", "afc,tdc"], 4), (["--controllers", "pd,tdc"], 0),
    (["--disturbances", "none,torque"], 3),
])
def test_claims_about_cases_not_run_are_not_judged_and_fail_the_check(run_cli, tmp_path: Path, args: list[str],
                                                                     judged: int) -> None:
    code, out, _ = run_cli("bench", *SHORT, *args, "--check", "--out", str(tmp_path / "o"))
    assert code == 1
    lines = [line for line in out.splitlines() if line.startswith(("PASS", "FAIL", "NOT JUDGED"))]
    assert len(lines) == 7 and sum(not line.startswith("NOT JUDGED") for line in lines) == judged
    assert all(line.endswith("a case it is about is not in this run") for line in lines if "NOT JUDGED" in line)
    claims = json.loads((tmp_path / "o" / "results.json").read_text())["paper_claims"]
    assert sum(c["holds"] is None for c in claims) == 7 - judged


@pytest.mark.parametrize("args", [
    ["-p", "afc.c=-1"], ["-p", "afc.c=0"], ["-p", "afc.c=nan"], ["-p", "afc.kc=inf"], ["--timestep", "0"],
    ["--duration", "-2"], ["--integrator", "leapfrog"], ["-p", "afc.c=abc"], ["--nonsense"],
    ["--controllers", "afc,lqr"], ["--disturbances", "none,wind"], ["-p", "pid.bandwidth_rad_s=10"],
    ["--controllers", "nowhere.py:Controller"],
])
def test_bad_input_is_one_line_exit_2_and_no_results(run_cli, tmp_path: Path, args: list[str]) -> None:
    code, out, err = run_cli("bench", *SHORT, *args, "--out", str(tmp_path / "o"))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("afc-mujoco: error: ")
    assert "Traceback" not in err + out
    assert not (tmp_path / "o" / "results.json").exists()


@pytest.mark.parametrize("args", [
    ["bench", *SHORT, "--out", ""], ["run", *SHORT, "--out", " "], ["sweep", "-p", "duration_s=0.05", "--out", ""],
    ["report", "results", "--to", ""],
])
def test_an_empty_output_folder_is_refused_not_taken_as_the_current_one(run_cli, tmp_path: Path, monkeypatch,
                                                                        args: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(*args)
    assert code == 2 and err.endswith("an empty path: give a folder\n") and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_unwritable_output_folder_is_a_one_line_error(run_cli, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_cli("bench", *SHORT, "--out", str(blocker / "sub"))
    assert code == 2 and "cannot write to output folder" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [
    ["--controller", "lqr"], ["--disturbance", "wind"], ["-p", "spring.stiffness_n_per_m=nan"],
    ["-p", "afc.kp=-5"], ["--controller", "pd", "-p", "pd.kd=0"], ["-p", "afc.c=0.5,0.8"],
    ["--disturbance", "none"],
])
def test_run_rejects_bad_scenarios(run_cli, tmp_path: Path, args: list[str]) -> None:
    code, _, err = run_cli("run", *SHORT, "--disturbance", "spring", *args,
                          "--out", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "results.json").exists()


def test_run_combines_disturbances_with_their_parameters(run_cli, tmp_path: Path) -> None:
    args = ["run", *SHORT, "--controller", "pd", "--disturbance", "torque", "--disturbance", "harmonic",
            "-p", "torque.torque_nm=2;-3", "-p", "harmonic.amplitude_n=4", "-p", "harmonic_frequency_rad_s=6",
            "--out", str(tmp_path)]
    assert run_cli(*args)[0] == 0
    (case,) = json.loads((tmp_path / "results.json").read_text())["cases"]
    assert case["controller"] == "pd" and case["disturbance"] == "harmonic+torque"
    assert case["parameters"]["disturbances"] == {
        "torque": {"torque_nm": [2.0, -3.0]},
        "harmonic": {"amplitude_n": 4.0, "frequency_rad_s": 6.0, "direction": [1.0, 0.0, 0.0]},
    }
    assert case["paper_mean_error_m"] is None and case["stable"]


@pytest.mark.parametrize("args", [
    ["--controller", "pd", "-p", "pd.kp=500"],
    ["--controller", "pd", "-p", "harmonic.amplitude_n=30"],
    ["--controller", "afc", "-p", "afc.kc=0.5"],
])
def test_paper_value_only_for_the_papers_own_case(run_cli, tmp_path: Path, args: list[str]) -> None:
    base = ["run", *SHORT, "--disturbance", "harmonic", "--out"]
    assert run_cli(*base, str(tmp_path / "paper"), "--controller", args[1])[0] == 0
    (paper_case,) = json.loads((tmp_path / "paper" / "results.json").read_text())["cases"]
    assert paper_case["paper_mean_error_m"] == TABLE_1_MEAN_ERROR_M[(args[1], "harmonic")]
    assert run_cli(*base, str(tmp_path / "other"), *args)[0] == 0
    (other,) = json.loads((tmp_path / "other" / "results.json").read_text())["cases"]
    assert other["paper_mean_error_m"] is None


def test_results_give_the_simulated_payload_and_reject_bad_disturbances(run_cli, tmp_path: Path) -> None:
    assert run_cli("run", *SHORT, "--out", str(tmp_path))[0] == 0
    (case,) = json.loads((tmp_path / "results.json").read_text())["cases"]
    assert case["parameters"]["payload_mass_kg"] == 0.1  # the MJCF's, stated rather than null
    for args in (["--disturbance", "spring", "-p", "spring.stiffness_n_per_m=-5"],
                 ["--disturbance", "harmonic", "-p", "harmonic.frequency_rad_s=-1"],
                 ["--disturbance", "torque", "-p", "torque.torque_nm=1e300;0"]):
        code, _, err = run_cli("run", *SHORT, *args, "--out", str(tmp_path / "bad"))
        assert code == 2 and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("args", "message"), [
    (["--controller", "pd", "-p", "afc.c=0.5"], "parameter 'afc.c' applies only to the afc controller"),
    (["-p", "spring.stiffness_n_per_m=10"],
     "parameter 'spring.stiffness_n_per_m' applies only to scenarios with the spring disturbance"),
    (["-p", "harmonic.amplitude_n=3"], "parameter 'harmonic.amplitude_n' applies only to scenarios with the harmonic"),
])
def test_run_refuses_options_that_do_not_apply(run_cli, tmp_path: Path, args: list[str], message: str) -> None:
    code, _, err = run_cli("run", *SHORT, *args, "--out", str(tmp_path))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "results.json").exists()


def test_bench_runs_a_field_of_controllers_and_disturbances(run_cli, tmp_path: Path) -> None:
    args = ["bench", "--duration", "0.5", "--no-record", "--controllers", "afc,pid,ctc,tdc,dob",
            "--disturbances", "none,friction,payload,spring+torque", "--out", str(tmp_path)]
    code, out, err = run_cli(*args)
    assert code == 0, err
    cases = json.loads((tmp_path / "results.json").read_text())["cases"]
    assert [(c["controller"], c["disturbance"]) for c in cases] == [
        (c, d) for c in ("afc", "pid", "ctc", "tdc", "dob") for d in ("none", "friction", "payload", "spring+torque")]
    assert all(c["stable"] for c in cases if c["controller"] in ("afc", "tdc", "dob"))
    assert all(c["paper_mean_error_m"] is None for c in cases if c["controller"] != "afc")
    for name in ("pid", "ctc", "tdc", "dob"):
        assert name in out


def test_sensors_preset_by_option_or_parameter(run_cli, tmp_path: Path) -> None:
    for name, args in (("option", ["--sensors", "lab"]), ("param", ["-p", "sensors=lab"])):
        assert run_cli("run", *SHORT, *args, "--out", str(tmp_path / name))[0] == 0
    option, param = (json.loads((tmp_path / n / "results.json").read_text())["cases"][0]["parameters"]
                     for n in ("option", "param"))
    assert option == param and option["sensors"]["angle"] == "encoder" and option["actuator"]["current_limit_a"] == 50
    code, _, err = run_cli("run", *SHORT, "--sensors", "lab", "-p", "sensors=ideal", "--out", str(tmp_path / "both"))
    assert code == 2 and err == f"{ERROR}--sensors and -p sensors=... both set sensors: give one\n"


@pytest.mark.parametrize("command", ["run", "bench"])
def test_settings_by_option_or_parameter(run_cli, tmp_path: Path, command: str) -> None:
    """-p duration_s / timestep_s / integrator (the sweep's names, which --help points to) as the options do;
    both ways, one line. (The options' defaults counted as a second value: "parameter 'duration_s' given
    twice" for a -p given once.)"""
    ways = {"option": ["--duration", "0.02", "--timestep", "0.002", "--integrator", "euler"],
            "param": ["-p", "duration_s=0.02", "-p", "timestep_s=0.002", "-p", "integrator=euler"]}
    for name, args in ways.items():  # the numpy path: no loop of its own to compile for Euler's split step
        assert run_cli("--engine", "numpy", command, *args, "--no-record", "--out", str(tmp_path / name))[0] == 0
    option, param = (json.loads((tmp_path / n / "results.json").read_text())["cases"] for n in ways)
    simulation = option[0]["parameters"]["simulation"]
    assert option == param and (simulation["timestep_s"], simulation["integrator"]) == (0.002, "euler"), simulation
    code, _, err = run_cli(command, "--duration", "0.02", "-p", "duration_s=0.02", "--out", str(tmp_path / "both"))
    assert code == 2 and err == f"{ERROR}--duration and -p duration_s=... both set duration_s: give one\n"
    assert not (tmp_path / "both").exists()


def _exit_now_script(body: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", "import atexit, threading, time\n"
                           "from afc_mujoco.cli.entry import exit_now\n" + body], capture_output=True, text=True)


def test_the_command_lines_fast_exit_runs_the_exit_handlers_and_flushes_its_output():
    """exit_now skips the interpreter's teardown, not the exit handlers, the buffered output, or a thread
    Python would wait for."""
    done = _exit_now_script("atexit.register(lambda: print('handler'))\nprint('output', end=' ')\nexit_now(3)")
    assert (done.returncode, done.stdout) == (3, "output handler\n")
    done = _exit_now_script("threading.Thread(target=lambda: (time.sleep(0.2), print('thread'))).start()\nexit_now(4)")
    assert (done.returncode, done.stdout) == (4, "thread\n")


def test_the_console_script_exits_with_the_commands_code():
    script = Path(sys.executable).parent / "afc-mujoco"
    command = [str(script)] if script.exists() else [sys.executable, "-m", "afc_mujoco"]
    bad = subprocess.run([*command, "bench", "--nonsense"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("afc-mujoco: error: No such option: --nonsense")
    version = subprocess.run([*command, "--version"], capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.startswith("afc-mujoco ")


@pytest.mark.parametrize(("args", "message"), [
    (["sweep", "--engine", "compiled", "-p", "afc.c=0.5"],
     "--engine is an option of afc-mujoco itself: give it before the command, as in afc-mujoco --engine ... sweep"),
    (["bench", "--version"], "--version is an option of afc-mujoco itself: afc-mujoco --version"),
])
def test_an_option_of_the_program_given_after_the_command_says_where_it_goes(run_cli, args, message):
    """(click suggested one of the command's own options: 'No such option: --engine (Possible options: --line)'.)"""
    code, _, err = run_cli(*args)
    assert (code, err) == (2, f"afc-mujoco: error: {message}\n")


def test_the_table_on_a_narrow_terminal_wraps_its_headers_and_cuts_no_value(run_cli, monkeypatch, tmp_path):
    """(On 80 columns the values were cut: 'mean (m…' over '0.09…'.)"""
    import io

    from rich.console import Console

    from afc_mujoco.cli import app as app_module

    screen = io.StringIO()
    monkeypatch.setattr(app_module, "console", Console(width=80, file=screen))
    code, _, err = run_cli("run", "--duration", "0.3", "--no-record", "--out", str(tmp_path / "out"))
    assert code == 0, err
    record = json.loads((tmp_path / "out" / "results.json").read_text())["cases"][0]
    text = screen.getvalue()
    for name in ("mean_error_m", "rms_error_m", "max_error_m"):
        assert f"{record[name] * 1e3:.4f}" in text, text
    assert "…" not in text


@pytest.mark.parametrize(("command", "old", "became"), [
    ("run", "--c", "-p afc.c=..."), ("bench", "--torque-nm", "-p torque.torque_nm=T1;T2"),
    ("sweep", "--inertia-model", "-p afc.model=..."),
])
def test_an_option_of_earlier_versions_says_what_it_became(run_cli, command: str, old: str, became: str) -> None:
    """(It said "No such option: --c", though the README lists what each renamed option became.)"""
    code, _, err = run_cli(command, old, "1")
    assert code == 2 and err == f"{ERROR}{old} is an option of earlier versions: it became {became}\n"


def test_bench_takes_one_value_per_parameter(run_cli, tmp_path: Path) -> None:
    """(-p afc.c=0.9,1.1 ran both, in rows the table could not tell apart, and judged the claims over them all.)"""
    code, _, err = run_cli("bench", *SHORT, "-p", "afc.c=0.9,1.1", "--out", str(tmp_path / "out"))
    assert code == 2 and err == f"{ERROR}bench takes one value per parameter, and -p afc.c=0.9,1.1 gives 2: use sweep to vary it\n"
    assert not (tmp_path / "out").exists()
    assert run_cli("bench", "--duration", "0.05", "--no-record", "-p", "torque.torque_nm=5;2", "--disturbances", "torque",
                   "--out", str(tmp_path / "vector"))[0] == 0  # a vector is one value


@pytest.mark.parametrize(("option", "name"), [("--duration", "duration_s"), ("--timestep", "timestep_s"),
                                              ("--sensors", "sensors")])
def test_a_setting_of_runs_given_to_sweep_says_its_parameter(run_cli, option: str, name: str) -> None:
    """(sweep --duration 2 said "No such option: --duration".)"""
    code, _, err = run_cli("sweep", option, "2", "-p", "afc.c=1")
    assert code == 2 and err == f"{ERROR}sweep takes {option} as -p {name}=VALUES (one value, a list or a range)\n"
