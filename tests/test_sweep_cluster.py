"""The Dask executor (extra 'cluster'): a local Dask cluster gives the local executor's files, byte for byte."""

from __future__ import annotations

import gc
import json
import sys

import pytest
from helpers import interrupted_sweep

pytest.importorskip("distributed", reason="the extra 'cluster' (dask[distributed]) is not installed")

from afc_mujoco.cli.app import main  # noqa: E402
from afc_mujoco.sweep.executors import ClusterError, DaskExecutor, LocalExecutor  # noqa: E402
from afc_mujoco.sweep.run import run_sweep  # noqa: E402
from afc_mujoco.sweep.spec import build_spec  # noqa: E402

GRID = ["afc.c=0.5,0.8,1.5", "disturbance=none,torque,harmonic", "timestep_s=0.001,0.002", "duration_s=0.3"]


def test_local_dask_cluster_gives_the_local_executors_results(tmp_path):
    spec = build_spec(params=GRID)
    local = run_sweep(spec, tmp_path / "local", executor=LocalExecutor(1), batch_size=4, draw=False)
    cluster = run_sweep(spec, tmp_path / "dask", executor=DaskExecutor(workers=2), batch_size=4, draw=False)
    assert cluster.complete and cluster.batches_run == local.batches_run == 6
    for name in ("results.csv", "results.json"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()
    assert json.loads((tmp_path / "dask" / "timings.json").read_text())["executor"] == "dask"


def test_sweep_command_runs_on_dask(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(sys, "argv", ["afc-mujoco", "sweep", *(a for p in GRID for a in ("-p", p)), "--executor", "dask",
                                      "--workers", "2", "--no-figures", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    assert exit_info.value.code == 0, err
    assert "dask executor, 2 workers" in out
    assert json.loads((tmp_path / "results.json").read_text())["scenarios_total"] == 18


def test_unreachable_scheduler_fails_before_the_sweep_starts():
    with pytest.raises(ClusterError, match="^cannot reach the Dask scheduler 'tcp://127.0.0.1:9': "):
        DaskExecutor("tcp://127.0.0.1:9", connect_timeout_s=1.0)


@pytest.mark.parametrize("address", ["foo", "tcp://[::1", "tcp://127.0.0.1:notaport"])
def test_a_failed_connection_leaves_no_client_to_the_garbage_collector(address):
    """A Client that failed to connect closes its event loop when collected; collected at a random later
    moment, inside another Client's start, that close deadlocked (distributed 2026.11): the executor collects
    it before it raises. With the collector off, nothing of it may be left alive."""
    from distributed import Client

    def clients() -> dict[int, object]:  # (type(), not isinstance: a dead weak proxy raises on the latter)
        return {id(o): o for o in gc.get_objects() if issubclass(type(o), Client)}

    gc.collect()
    gc.disable()
    try:
        before = clients()  # an earlier test's, still referenced
        with pytest.raises(ClusterError):
            DaskExecutor(address, connect_timeout_s=2)
        left = [o for key, o in clients().items() if key not in before]
    finally:
        gc.enable()
    assert left == []


def test_an_existing_scheduler_by_address(tmp_path):
    import logging

    from distributed import LocalCluster

    spec = build_spec(params=GRID[:2] + ["duration_s=0.2"])
    local = run_sweep(spec, tmp_path / "local", executor=LocalExecutor(1), draw=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        executor = DaskExecutor(cluster.scheduler_address)
        assert executor.workers == 2  # the cluster's threads
        remote = run_sweep(spec, tmp_path / "remote", executor=executor, draw=False)
    assert remote.batches_total == local.batches_total
    assert (tmp_path / "remote" / "results.json").read_bytes() == (tmp_path / "local" / "results.json").read_bytes()


def test_the_sweep_command_on_a_scheduler_cuts_and_says_by_the_clusters_threads(monkeypatch, capsys, tmp_path):
    """(Without --workers it took this machine's cores: "dask executor, 2 workers" and timings.json's 2 for a
    cluster of one worker thread.)"""
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        monkeypatch.setattr(sys, "argv", ["afc-mujoco", "sweep", "-p", "afc.c=0.5,0.8", "-p", "duration_s=0.05",
                                          "--scheduler", cluster.scheduler_address, "--no-figures",
                                          "--out", str(tmp_path)])
        with pytest.raises(SystemExit) as exit_info:
            main()
    out, err = capsys.readouterr()
    assert exit_info.value.code == 0, err
    assert "dask executor, 1 worker)" in out and json.loads((tmp_path / "timings.json").read_text())["workers"] == 1


def test_ctrl_c_on_a_dask_sweep_is_one_line_with_no_worker_tracebacks(tmp_path):
    """SIGINT to the process group, as a terminal sends it: the local cluster's worker processes ignore it (they
    are started with it ignored), so stderr holds the progress and the one 'interrupted' line, no traceback."""
    code, err = interrupted_sweep(["--engine", "numpy", "sweep", "-p", "afc.c=0.3:0.9:16", "-p", "duration_s=20",
                                   "--batch-size", "2", "--executor", "dask", "--workers", "2", "--no-figures"],
                                  tmp_path / "sweep", batches=1)
    assert code == 130, err
    assert "Traceback" not in err and err.splitlines()[-1].startswith("afc-mujoco: interrupted: "), err
