"""The command line as a user meets it: files written, exit codes, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from afc_mujoco.paper.table import TABLE_1_MEAN_ERROR_M

SHORT = ["--duration", "1.0", "--no-record"]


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
    assert "wall_time_s" in json.loads((tmp_path / "timings.json").read_text())
    assert "wall" not in (tmp_path / "results.json").read_text()
    for case in ("none", "torque", "spring", "harmonic"):
        assert case in out


def test_identical_runs_give_byte_identical_results(run_cli, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert run_cli("bench", *SHORT, "--out", str(tmp_path / name))[0] == 0
    assert (tmp_path / "a" / "results.json").read_bytes() == (tmp_path / "b" / "results.json").read_bytes()


def test_options_reach_the_scenarios(run_cli, tmp_path: Path) -> None:
    args = ["bench", *SHORT, "--c", "0.6", "--kc", "0.9", "--timestep", "0.002", "--integrator",
            "euler", "--feedforward", "--out", str(tmp_path)]
    assert run_cli(*args)[0] == 0
    afc = json.loads((tmp_path / "results.json").read_text())["cases"][0]["parameters"]
    assert afc["gains"]["c"] == 0.6 and afc["gains"]["kc"] == 0.9 and afc["gains"]["feedforward"] is True
    assert afc["simulation"] == {"timestep_s": 0.002, "integrator": "euler", "duration_s": 1.0}


def test_check_passes_at_paper_settings_and_fails_when_afc_is_unstable(run_cli, tmp_path: Path) -> None:
    assert run_cli("bench", *SHORT, "--check", "--out", str(tmp_path / "ok"))[0] == 0
    code, out, _ = run_cli("bench", *SHORT, "--check", "--c", "1.5",
                          "--out", str(tmp_path / "bad"))
    assert code == 1
    assert "FAIL" in out and "UNSTABLE" in out
    text = (tmp_path / "bad" / "results.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    cases = json.loads(text)["cases"]
    unstable = [c for c in cases if not c["stable"]]
    assert unstable and all(c["controller"] == "afc" and c["mean_error_m"] is None for c in unstable)
    assert all(c["stable"] and c["mean_error_m"] > 0 for c in cases if c["controller"] == "pd")


@pytest.mark.parametrize("args", [
    ["--c", "-1"], ["--c", "0"], ["--c", "nan"], ["--kc", "inf"], ["--timestep", "0"],
    ["--duration", "-2"], ["--integrator", "leapfrog"], ["--c", "abc"], ["--nonsense"],
])
def test_bad_input_is_one_line_exit_2_and_no_results(run_cli, tmp_path: Path, args: list[str]) -> None:
    code, out, err = run_cli("bench", *SHORT, *args, "--out", str(tmp_path / "o"))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("afc-mujoco: error: ")
    assert "Traceback" not in err + out
    assert not (tmp_path / "o" / "results.json").exists()


def test_unwritable_output_folder_is_a_one_line_error(run_cli, tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_cli("bench", *SHORT, "--out", str(blocker / "sub"))
    assert code == 2 and "cannot write to output folder" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [
    ["--controller", "lqr"], ["--disturbance", "wind"], ["--spring-stiffness", "nan"],
    ["--kp", "-5"], ["--controller", "pd", "--kd", "0"],
])
def test_run_rejects_bad_scenarios(run_cli, tmp_path: Path, args: list[str]) -> None:
    code, _, err = run_cli("run", *SHORT, "--disturbance", "spring", *args,
                          "--out", str(tmp_path))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "results.json").exists()


def test_run_combines_disturbances_with_their_parameters(run_cli, tmp_path: Path) -> None:
    args = ["run", *SHORT, "--controller", "pd", "--disturbance", "torque", "--disturbance", "harmonic",
            "--torque-nm", "2", "-3", "--harmonic-amplitude", "4", "--harmonic-frequency", "6",
            "--out", str(tmp_path)]
    assert run_cli(*args)[0] == 0
    (case,) = json.loads((tmp_path / "results.json").read_text())["cases"]
    assert case["controller"] == "pd" and case["disturbance"] == "harmonic+torque"
    assert case["parameters"]["disturbances"] == {
        "torque": {"torque_nm": [2.0, -3.0]},
        "harmonic": {"amplitude_n": 4.0, "frequency_rad_s": 6.0, "direction": [1.0, 0.0]},
    }
    assert case["paper_mean_error_m"] is None and case["stable"]


@pytest.mark.parametrize("args", [
    ["--controller", "pd", "--kp", "500"],
    ["--controller", "pd", "--harmonic-amplitude", "30"],
    ["--controller", "afc", "--kc", "0.5"],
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
    for args in (["--disturbance", "spring", "--spring-stiffness", "-5"],
                 ["--disturbance", "harmonic", "--harmonic-frequency", "-1"],
                 ["--disturbance", "torque", "--torque-nm", "1e300", "0"]):
        code, _, err = run_cli("run", *SHORT, *args, "--out", str(tmp_path / "bad"))
        assert code == 2 and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("args", "message"), [
    (["--controller", "pd", "--c", "0.5"], "--c applies to AFC only, not to --controller pd"),
    (["--spring-stiffness", "10"], "--spring-stiffness applies to the spring disturbance: add --disturbance spring"),
    (["--harmonic-amplitude", "nan"], "--harmonic-amplitude applies to the harmonic disturbance"),
])
def test_run_refuses_options_that_do_not_apply(run_cli, tmp_path: Path, args: list[str], message: str) -> None:
    code, _, err = run_cli("run", *SHORT, *args, "--out", str(tmp_path))
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "results.json").exists()
