"""One run per output folder: bench, run and sweep refuse another run's files unless --overwrite, which
removes them first; a folder in use is refused; results.json and recording.rrd never mismatch; `report`
checks the pair, the shape of results.json, and replaces the figures of an earlier report."""

from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from afc_mujoco.outputs import OutputFolder

RUN = ["run", "--duration", "0.05"]
BENCH = ["bench", "--duration", "0.05"]
SWEEP = ["sweep", "-p", "afc.c=0.5,0.8", "-p", "duration_s=0.05", "--workers", "1"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under folder (hidden ones too) and its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_line_error(code: int, err: str) -> str:
    assert code == 2, err
    assert err.startswith("afc-mujoco: error: ") and err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize(("first", "second", "kind"), [
    (BENCH, SWEEP, "a run"), (SWEEP, BENCH, "a sweep"), (BENCH, RUN, "a run"), (RUN, BENCH, "a run"),
])
def test_a_folder_holding_another_run_is_refused_and_left_as_it_was(run_cli, tmp_path, first, second, kind):
    out = str(tmp_path / "out")
    assert run_cli(*first, "--out", out)[0] == 0
    before = _snapshot(tmp_path / "out")
    code, _, err = run_cli(*second, "--out", out)
    err = _one_line_error(code, err)
    assert f"'{out}' already holds {kind} (results.json" in err and "--overwrite" in err
    assert _snapshot(tmp_path / "out") == before


def test_overwrite_removes_every_file_of_the_old_run_and_keeps_the_users_own(run_cli, tmp_path):
    out = tmp_path / "out"
    assert run_cli(*SWEEP, "--out", str(out))[0] == 0
    assert (out / "plan.json").is_file() and any((out / "batches").iterdir()) and any((out / "figures").iterdir())
    (out / "notes.txt").write_text("mine")
    (out / ".results.json.1234abcd.partial").write_text("left by a killed run")
    assert run_cli(*RUN, "--overwrite", "--out", str(out))[0] == 0
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "recording.rrd", "results.json", "timings.json"]
    (case,) = json.loads((out / "results.json").read_text())["cases"]
    assert case["controller"] == "afc" and case["parameters"]["simulation"]["duration_s"] == 0.05


def test_run_after_bench_and_report_leaves_none_of_the_benchs_figures(run_cli, tmp_path):
    pytest.importorskip("matplotlib")
    out, elsewhere = tmp_path / "results", tmp_path / "figures"
    assert run_cli(*BENCH, "--out", str(out))[0] == 0
    assert run_cli("report", str(out))[0] == 0
    shutil.copytree(out / "figures", elsewhere)  # the bench's report, also in a folder of its own ...
    (elsewhere / "stability_map.png").write_bytes(b"a sweep's figure kept here")  # ... beside a file not its
    assert run_cli(*RUN, "--disturbance", "torque", "--overwrite", "--out", str(out))[0] == 0
    assert not (out / "figures").exists()
    assert run_cli("report", str(out), "--to", str(elsewhere))[0] == 0  # replaces the report, not the rest
    assert sorted(p.name for p in elsewhere.iterdir()) == [
        "overview.png", "path_torque.png", "stability_map.png", "table.md", "track_error_torque.png"]


@pytest.mark.parametrize("command", [[*BENCH, "--overwrite"], [*RUN, "--overwrite"], [*SWEEP, "--overwrite"],
                                     [*SWEEP, "--resume"]])  # (--resume with --overwrite is refused first)
def test_a_folder_in_use_is_refused_even_with_overwrite(run_cli, tmp_path, command):
    out = tmp_path / "out"
    with OutputFolder.open(out):  # as another command holds it while it runs
        code, _, err = run_cli(*command, "--out", str(out))
    err = _one_line_error(code, err)
    assert err == (f"afc-mujoco: error: '{out}' is in use by another afc-mujoco command: wait for it to finish, "
                   "or choose another --out\n")
    assert list(out.iterdir()) == []


def test_two_sweeps_with_overwrite_at_once_do_not_mix(tmp_path):
    """Two real processes started together on one folder: one runs, the other is refused (or, should they
    not overlap, runs after it); the folder holds one sweep's files, never a mix."""
    out = tmp_path / "out"
    sweeps = [[sys.executable, "-m", "afc_mujoco", "sweep", "-p", "afc.c=0.5:0.8:4", "-p", f"afc.kc={kc}",
               "-p", "duration_s=20", "--workers", "1", "--no-figures", "--overwrite", "--out", str(out)]
              for kc in (0.8, 0.9)]  # about a second each, once loaded
    processes = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for args in sweeps]
    errors = [p.communicate(timeout=120)[1] for p in processes]
    codes = sorted(p.returncode for p in processes)
    assert codes == [0, 2], errors
    (refused,) = [e for p, e in zip(processes, errors, strict=True) if p.returncode == 2]
    assert refused.endswith("is in use by another afc-mujoco command: wait for it to finish, or choose another --out\n")
    scenarios = json.loads((out / "results.json").read_text())["scenarios"]
    assert len(scenarios) == 4 and len({s["sweep"]["afc.kc"] for s in scenarios}) == 1
    assert len(list((out / "batches").iterdir())) == len(json.loads((out / "plan.json").read_text())["batches"])


@pytest.mark.parametrize("name", ["results.json", "recording.rrd", "timings.json"])
def test_a_folder_in_the_place_of_a_result_file_is_refused_before_the_run(run_cli, tmp_path, name):
    out = tmp_path / "out"
    (out / name).mkdir(parents=True)
    code, _, err = run_cli(*RUN, "--overwrite", "--out", str(out))
    assert _one_line_error(code, err) == (f"afc-mujoco: error: '{out / name}' is in the way: a run writes a file "
                                          "there; move it away or choose another --out\n")
    assert [p.name for p in out.iterdir()] == [name] and not any((out / name).iterdir())


def test_a_kill_between_the_recordings_rename_and_results_json_leaves_no_mismatched_pair(
        run_cli, tmp_path, monkeypatch):
    import afc_mujoco.cli.app as app

    out = tmp_path / "out"
    assert run_cli(*RUN, "--out", str(out))[0] == 0
    old_recording = (out / "recording.rrd").read_bytes()

    def killed(*args, **kwargs):  # the recording is in place; results.json is not
        raise KeyboardInterrupt

    monkeypatch.setattr(app, "write_results", killed)
    code, _, err = run_cli(*RUN, "-p", "afc.c=0.6", "--overwrite", "--out", str(out))
    assert code == 130 and err == "afc-mujoco: aborted\n"
    assert sorted(p.name for p in out.iterdir()) == ["recording.rrd"]  # the new one, alone
    assert (out / "recording.rrd").read_bytes() != old_recording
    monkeypatch.undo()
    code, _, err = run_cli("report", str(out))
    assert _one_line_error(code, err) == f"afc-mujoco: error: no results.json in '{out}'\n"
    assert "already holds a run (recording.rrd)" in run_cli(*RUN, "--out", str(out))[2]


def test_report_refuses_a_recording_that_holds_more_cases_than_results_json(run_cli, tmp_path):
    bench, run = tmp_path / "bench", tmp_path / "run"
    assert run_cli(*BENCH, "--out", str(bench))[0] == 0
    assert run_cli(*RUN, "--out", str(run))[0] == 0
    (run / "recording.rrd").write_bytes((bench / "recording.rrd").read_bytes())  # afc/none is in both
    code, _, err = run_cli("report", str(run))
    assert "does not hold the run of results.json" in _one_line_error(code, err)


@pytest.mark.parametrize(("results", "message"), [
    ("[]", "is not a results.json of bench or run: it has no list of cases"),
    ('{"cases": 3}', "is not a results.json of bench or run: it has no list of cases"),
    ('{"cases": []}', "is not a results.json of bench or run: it has no list of cases"),
    ('{"cases": [1]}', "case 0 is not a case record of bench or run"),
    ('{"cases": [{"controller": "afc"}]}', "case 0 is not a case record of bench or run"),
    ('{"scenarios": [], "swept": []}', "holds a sweep's results"),
    ("{not json", "cannot read"),
])
def test_report_of_a_results_json_of_the_wrong_shape_is_one_line(run_cli, tmp_path, results, message):
    out = tmp_path / "out"
    assert run_cli(*RUN, "--out", str(out))[0] == 0
    (out / "results.json").write_text(results)
    code, _, err = run_cli("report", str(out))
    assert message in _one_line_error(code, err)
    assert not (out / "figures").exists()


def test_report_of_a_sweep_folder_says_it_is_a_sweeps(run_cli, tmp_path):
    out = tmp_path / "sweep"
    assert run_cli(*SWEEP, "--out", str(out), "--no-figures")[0] == 0
    code, _, err = run_cli("report", str(out))
    assert "holds a sweep's results: a sweep draws its own figures" in _one_line_error(code, err)
    assert "bench" not in err


def test_report_into_the_folder_of_another_run_is_refused(run_cli, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    for out in (first, second):
        assert run_cli(*RUN, "--out", str(out))[0] == 0
    before = sorted(p.name for p in second.iterdir())
    code, _, err = run_cli("report", str(first), "--to", str(second))
    assert f"'{second}' holds another run (results.json): give --to a folder of its own" in _one_line_error(code, err)
    assert sorted(p.name for p in second.iterdir()) == before
    assert run_cli("report", str(first), "--to", str(first))[0] == 0  # its own folder is its own


def test_a_folder_a_report_was_written_into_is_a_runs_and_overwrite_removes_the_report(run_cli, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert run_cli(*RUN, "--out", str(first))[0] == 0
    assert run_cli("report", str(first), "--to", str(second))[0] == 0
    code, _, err = run_cli(*RUN, "--out", str(second))
    assert "already holds a run (a report's table.md and figures): add --overwrite" in _one_line_error(code, err)
    assert run_cli(*RUN, "--out", str(second), "--overwrite")[0] == 0
    assert not list(second.glob("*.png")) and not (second / "table.md").exists()  # none of first's figures left


def test_report_of_a_results_file_asks_for_its_folder(run_cli, tmp_path):
    out = tmp_path / "out"
    assert run_cli(*RUN, "--out", str(out))[0] == 0
    code, _, err = run_cli("report", str(out / "results.json"))
    assert f"'{out / 'results.json'}' is a file: give the folder of a run ('{out}')" in _one_line_error(code, err)


def test_a_record_with_a_wrong_type_is_refused(run_cli, tmp_path):
    out = tmp_path / "out"
    assert run_cli(*RUN, "--out", str(out))[0] == 0
    data = json.loads((out / "results.json").read_text())
    data["cases"][0]["mean_error_m"] = "small"
    (out / "results.json").write_text(json.dumps(data))
    code, _, err = run_cli("report", str(out))
    assert "case 0 is not a case record" in _one_line_error(code, err)


def test_the_command_to_open_a_recording_pastes_whole_into_a_shell(run_cli, tmp_path):
    """(An --out with a space was printed bare in `afc-mujoco view ...`: pasted, the shell split it.)"""
    out = tmp_path / "my run ü"
    code, said, _ = run_cli(*RUN, "--out", str(out))
    assert code == 0 and (out / "recording.rrd").exists()
    command = said.split("open it with `")[1].split("`")[0]
    assert shlex.split(command) == ["afc-mujoco", "view", str(out)], said
