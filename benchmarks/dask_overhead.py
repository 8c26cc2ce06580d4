"""What the Dask executor adds to a sweep, against the local process pool, on this machine.

The same sweep (AFC, c: 8 values x the 4 disturbance cases, 10 s each, RK4, 1 ms: 32 scenarios)
through `run_sweep` with the local executor and with a local Dask cluster of as many workers,
end to end (the cluster's start and its shutdown included), interleaved, best of --repeats;
and how many scenario-seconds per second one core simulates in the sweep.

    python benchmarks/dask_overhead.py [--repeats 2] [--workers 2] [--json benchmarks/dask_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from afc_mujoco.sweep.executors import DaskExecutor, LocalExecutor
from afc_mujoco.sweep.run import run_sweep
from afc_mujoco.sweep.spec import build_spec

PARAMS = ("c=0.45:0.8:8", "disturbance=none,torque,spring,harmonic", "duration_s=10")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    spec = build_spec(params=list(PARAMS))
    walls: dict[str, list[float]] = {"local": [], "dask": []}
    for _ in range(args.repeats):
        for name in walls:
            executor = LocalExecutor(args.workers) if name == "local" else DaskExecutor(workers=args.workers)
            with tempfile.TemporaryDirectory() as folder:
                start = time.perf_counter()
                outcome = run_sweep(spec, Path(folder) / "sweep", executor=executor, draw=False)
                walls[name].append(time.perf_counter() - start)
    scenario_seconds = outcome.scenarios_total * 10.0
    local, dask = min(walls["local"]), min(walls["dask"])
    result = {
        "sweep": "afc-mujoco sweep " + " ".join(f"-p {p}" for p in PARAMS),
        "workers": args.workers,
        "engine": os.environ.get("AFC_MUJOCO_ENGINE", "auto"),
        "local_wall_s": local,
        "dask_wall_s": dask,
        "dask_adds_s": dask - local,
        "dask_adds_per_worker_s": (dask - local) / args.workers,
        "scenario_seconds_per_s_per_core_local": scenario_seconds / local / args.workers,
        "spread_s": {name: [min(t), max(t)] for name, t in walls.items()},
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
