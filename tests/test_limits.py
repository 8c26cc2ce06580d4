"""Bounded work: a run or sweep larger than the machine can take is refused before it starts, in one line
that gives its size; --workers is capped at the machine's cores."""

from __future__ import annotations

import os
import shutil
import time

import pytest

from afc_mujoco import limits
from afc_mujoco.sweep.spec import build_spec


def _refused(run_cli, *args: str) -> str:
    start = time.perf_counter()
    code, out, err = run_cli(*args)
    assert code == 2, out + err
    assert err.startswith("afc-mujoco: error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert time.perf_counter() - start < 5  # refused, not tried
    return err


@pytest.mark.parametrize(("args", "size"), [
    (["run", "--duration", "1e300", "--timestep", "1e-300"], "more steps than a float counts (1e+300 s at 1e-300 s) "
     "needs more memory than any machine has"),  # ("inf steps", "than can be counted" before)
    (["run", "--timestep", "1e-320", "--duration", "0.01"], "more steps than a float counts"),
    (["run", "--duration", "1e15", "--no-record"], "1e+18 steps (1e+15 s at 0.001 s)"),
    (["bench", "--duration", "1e5"], "1e+08 steps (100000 s at 0.001 s) needs about"),
    (["sweep", "-p", "duration_s=1e9"], "1e+12 steps (1e+09 s at 0.001 s) needs about 256.0 TB"),
    (["sweep", "-p", "timestep_s=1e-300"], "1e+301 steps (10 s at 1e-300 s)"),
])
def test_too_many_steps_are_refused_with_their_size_and_nothing_written(run_cli, tmp_path, args, size):
    err = _refused(run_cli, *args, "--out", str(tmp_path / "out"))
    assert size in err and "this machine allows" in err
    assert not (tmp_path / "out").exists()


def test_too_many_combinations_are_refused_before_any_is_built(run_cli, tmp_path):
    err = _refused(run_cli, "sweep", "-p", "afc.c=0.1:1:1000", "-p", "afc.kc=0.1:1:1000", "-p", "afc.kp=1:2:1000",
                   "--out", str(tmp_path / "out"))
    assert "the sweep has 1,000,000,000 combinations of parameters, more than the 100,000" in err
    with pytest.raises(limits.LimitError):
        build_spec(params=["afc.c=0.1:1:1000", "afc.kc=0.1:1:101"]).points()
    assert not (tmp_path / "out").exists()


def test_memory_of_traces_counts_only_when_recording(run_cli, tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "memory_limit_bytes", lambda: 4_000_000)
    err = _refused(run_cli, "bench", "--duration", "2", "--out", str(tmp_path / "a"))
    # 8 arms x 2000 steps x 384 B + 2000 steps x 256 B
    assert "a run of 8 scenarios of 2e+03 steps (2 s at 0.001 s) needs about 6.7 MB of memory, more than the " \
           "4.0 MB this machine allows" in err and err.endswith("or add --no-record\n")
    assert run_cli("bench", "--duration", "2", "--no-record", "--out", str(tmp_path / "b"))[0] == 0


def test_memory_of_a_sweep_counts_its_scenarios_and_the_batches_running_at_once(tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "memory_limit_bytes", lambda: 4_000_000)
    # 300 x 16 kB for the scenarios, and 2 x 1000 steps x 256 B for the two batches that run at once
    with pytest.raises(limits.LimitError, match=r"a sweep of 300 scenarios \(the longest 1e\+03 steps\) on 2 workers "
                                                r"needs about 5\.4 MB of memory, more than the 4\.0 MB"):
        limits.check_sweep([(100, 1000.0)] * 3, workers=2)
    limits.check_sweep([(100, 1000.0)] * 2, workers=2)  # 3.8 MB
    with pytest.raises(limits.LimitError, match="1 worker needs about 2.6 GB"):
        limits.check_sweep([(1, 1e7)] * 2, workers=1)


def test_a_recording_larger_than_the_free_disk_is_refused(run_cli, tmp_path, monkeypatch):
    monkeypatch.setattr(limits.shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9 - 10**6, 10**6))
    err = _refused(run_cli, "bench", "--duration", "0.05", "--out", str(tmp_path / "out"))
    assert f"the recording would take about 4.3 MB, and '{tmp_path / 'out'}' has 1.0 MB free: add --no-record" in err
    assert not (tmp_path / "out").exists()
    assert run_cli("bench", "--duration", "0.05", "--no-record", "--out", str(tmp_path / "out"))[0] == 0


def test_workers_are_capped_at_the_cores_with_a_note(run_cli, tmp_path):
    cores = os.cpu_count() or 1
    code, out, err = run_cli("sweep", "-p", "afc.c=0.5", "-p", "duration_s=0.05", "--workers", str(cores + 7),
                             "--out", str(tmp_path))
    assert code == 0
    assert f"afc-mujoco: --workers {cores + 7} is more than this machine's {cores} cores: using {cores}\n" in err
    assert f"{cores} worker" in out
