"""Where a sweep worker's time goes: one batch of throughput.py's sweep in a new process, phase by phase.

The local executor spawns its workers and hands each a batch. Here a spawned process does what a
worker does with the first 250-arm batch of throughput.py's 1,000-scenario sweep (AFC, RK4, 1 ms,
10 s), timing each phase from the moment the parent starts it: the interpreter's start (spawn),
the package's imports, the compiled engine's start (numba's import and the cached loop's load,
through a batch of one arm per disturbance kind of the big batch, stepped 10 times: the same loop),
the batch's build (`BatchRun`: model, reference, parts), its loop (`BatchRun.run`) and the pickling
of its results (what the pool sends back); making the batch is not timed (a worker receives it). A second spawned process does what the sweep's bare
ceiling does with the same batch (throughput.py: imports, build, bare `mj_step` from Python). Best
of --repeats by total, the two interleaved. The loop is loaded from numba's cache (run throughput.py or the
sweep once first, or the first repeat compiles it: the best of several is then the cached one).

    python benchmarks/sweep_worker.py [--repeats 3] [--json benchmarks/sweep_worker.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pickle
import platform
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from installed_bytecode import compile_package

PHASES = {
    "closed loop": ("start", "imports", "engine start", "build", "loop", "results"),
    "bare": ("start", "imports", "build", "bare steps"),
}


def _sweep_params() -> list[str]:
    """throughput.py's sweep of ten-second scenarios (imported when called: not among a worker's timed imports)."""
    from throughput import SWEEP_PARAMS

    return [*SWEEP_PARAMS, "duration_s=10.0"]


def _first_batch() -> list[Any]:
    from afc_mujoco.sweep.executors import DEFAULT_BATCH_SIZE, plan_batches
    from afc_mujoco.sweep.parameters import scenarios_of
    from afc_mujoco.sweep.spec import build_spec

    scenarios = scenarios_of(build_spec(params=_sweep_params()).points())
    return list(plan_batches(scenarios, batch_size=DEFAULT_BATCH_SIZE, workers=2)[0].scenarios)


def _closed_loop(started: float, report: Any) -> None:
    """A worker's phases [s] onto report (the batch's planning excluded: a worker receives it made)."""
    running = time.time()
    import afc_mujoco.sweep.run  # noqa: F401  (what a worker imports to unpickle a batch and run it)
    from afc_mujoco.sim.simulation import BatchRun, simulate

    imported = time.time()
    scenarios = _first_batch()
    planned = time.time()
    one_per_kind = {repr(s.disturbances): s for s in scenarios}.values()  # the batch's parts: the same loop
    simulate([replace(s, simulation=replace(s.simulation, duration_s=10 * s.simulation.timestep_s))
              for s in one_per_kind])
    engine = time.time()
    run = BatchRun(scenarios)
    built = time.time()
    results = run.run()
    ran = time.time()
    pickle.dumps(results)
    report.put([running - started, imported - running, engine - planned, built - engine, ran - built,
                time.time() - ran])


def _bare(started: float, report: Any) -> None:
    """The ceiling's worker's phases [s] onto report, as `_closed_loop`'s."""
    running = time.time()
    from throughput import bare_step_time  # as the ceiling's workers do (throughput.py is their main module)

    from afc_mujoco.sim.simulation import BatchRun

    imported = time.time()
    scenarios = _first_batch()
    planned = time.time()
    run = BatchRun(scenarios)
    built = time.time()
    bare_step_time(run)
    report.put([running - started, imported - running, built - planned, time.time() - built])


def _phases(target: Any) -> list[float]:
    context = multiprocessing.get_context("spawn")
    report = context.Queue()
    started = time.time()
    process = context.Process(target=target, args=(started, report))
    process.start()
    phases: list[float] = report.get(timeout=600)
    process.join()
    return phases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    compile_package()
    load = os.getloadavg()
    runs: dict[str, list[list[float]]] = {name: [] for name in PHASES}
    for _ in range(args.repeats):
        for name, target in (("closed loop", _closed_loop), ("bare", _bare)):
            runs[name].append(_phases(target))
    best = {name: dict(zip(PHASES[name], min(r, key=sum), strict=True)) for name, r in runs.items()}
    n = len(_first_batch())
    for name, phases in best.items():
        print(f"{name:12s} " + " | ".join(f"{phase} {s:.2f} s" for phase, s in phases.items())
              + f" | total {sum(phases.values()):.2f} s")
    ratio = sum(best["bare"].values()) / sum(best["closed loop"].values())
    print(f"one worker's {n}-arm batch: bare / closed loop {ratio:.2f}; loop / bare steps "
          f"{best['bare']['bare steps'] / best['closed loop']['loop']:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps({
            "what": f"one {n}-arm batch of throughput.py's sweep in a spawned process, phase by phase [s]",
            "sweep": _sweep_params(),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
            "load_average_at_start": load,
            "engine": os.environ.get("AFC_MUJOCO_ENGINE", "auto"),
            "repeats": args.repeats,
            "best": best,
            "all": runs,
            "bare_over_closed_loop": ratio,
        }, indent=2) + "\n")


if __name__ == "__main__":
    main()
