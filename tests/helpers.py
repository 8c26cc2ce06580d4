"""Test helpers: a controller built outside the simulation loop, on a batch model of its own; a batch's
results against solo runs; a small disk; Ctrl-C to a sweep on the command line."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from afc_mujoco.arms.model import BatchModel
from afc_mujoco.arms.path import JointReference
from afc_mujoco.controllers import Controller, ControllerContext
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.parameters import Parameters
from afc_mujoco.sim.scenario import Scenario
from afc_mujoco.sim.simulation import ScenarioResult, simulate


def controller_for(cls: type[Controller], params: Sequence[Parameters], batch: BatchModel,
                   reference: JointReference | None = None, nominal: BatchModel | None = None) -> Controller:
    """cls driving every arm of batch ("plant" dynamics: batch; "nominal": nominal, or batch)."""
    n = batch.n_arms
    if reference is None:
        zeros = np.zeros((1, batch.n_joints))
        reference = JointReference(time_s=np.zeros(1), q=zeros, qd=zeros, qdd=zeros, end_point=np.zeros((1, 3)))
    models = {"plant": batch, "nominal": nominal or batch}
    context = ControllerContext(n_arms=n, n_joints=batch.n_joints, timestep_s=batch.model.opt.timestep,
                                kt=batch.motor_gear, reference=reference,
                                dynamics=lambda source: DynamicsModel(models[source], slice(0, n)))
    return cls(params, context)


@contextmanager
def small_tmpfs(folder: Path, size: str) -> Iterator[Path]:
    """A tmpfs of the given size (e.g. "256k") mounted at folder/disk; skips the test unless root can mount it."""
    disk = folder / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(disk)],
                                           capture_output=True).returncode != 0:
        pytest.skip("needs root to mount a small tmpfs")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def assert_solo_results(batch: Sequence[ScenarioResult], scenarios: Sequence[Scenario]) -> None:
    """Each result of a batch is its scenario's solo run, bit for bit: verdict, metrics, every trace."""
    for position, (together, scenario) in enumerate(zip(batch, scenarios, strict=True)):
        (alone,) = simulate([scenario], keep_traces=True)
        assert together.scenario is scenario
        assert (together.stable, together.diverged_at_s, together.metrics) == (
            alone.stable, alone.diverged_at_s, alone.metrics), position
        for field in dataclasses.fields(alone.traces):
            a, b = getattr(together.traces, field.name), getattr(alone.traces, field.name)
            if b is None:
                assert a is None
            else:
                np.testing.assert_array_equal(a, b, err_msg=f"{position} {field.name}")


def interrupted_sweep(args: Sequence[str], out: Path, *, batches: int) -> tuple[int, str]:
    """`afc-mujoco ARGS --out out` (a sweep) in a new process group, sent SIGINT (as a terminal sends it to the
    whole group) once `batches` batch files are on disk: its exit code and stderr."""
    process = subprocess.Popen([sys.executable, "-m", "afc_mujoco", *args, "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not (out / "batches").is_dir() or len(list((out / "batches").glob("batch-*.json"))) < batches:
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no batch finished within 120 s"
        time.sleep(0.02)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    return process.returncode, err
