"""How fast is `afc-mujoco bench`, against bare MuJoCo stepping of the same model?

Runs the paper's eight cases (one batch of eight arms, 10 s, RK4, 1 ms) through the closed-loop
simulation, then steps the same compiled eight-arm model with `mj_step` alone for the same number
of steps, in the same process, several times each; reports the best of each and their ratio.
The machine is shared and noisy: compare the ratio, not the absolute times.

    python benchmarks/bench_speed.py [--repeats 5] [--json benchmarks/bench_speed.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import mujoco
import numpy as np

from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.paper.bench import bench_scenarios
from afc_mujoco.sim.scenario import SimulationSettings
from afc_mujoco.sim.simulation import BatchRun


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args()

    settings = SimulationSettings()
    scenarios = bench_scenarios(AFCGains(), PDGains(), settings)
    n_arms, n_steps = len(scenarios), settings.n_steps
    closed, bare = [], []
    for _ in range(args.repeats):
        start = time.perf_counter()
        run = BatchRun(scenarios)  # model compilation is part of what `bench` costs
        run.run()
        closed.append(time.perf_counter() - start)

        model = run.batch.model
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        start = time.perf_counter()
        for _ in range(n_steps):
            mujoco.mj_step(model, data)
        bare.append(time.perf_counter() - start)

    arm_steps = n_arms * n_steps
    result = {
        "what": "bench's eight cases, 10 s at 1 ms RK4, one batch of 8 arms",
        "repeats": args.repeats,
        "bench_wall_time_s": min(closed),
        "bench_arm_steps_per_s": arm_steps / min(closed),
        "bare_mj_step_wall_time_s": min(bare),
        "bare_arm_steps_per_s": arm_steps / min(bare),
        "closed_loop_over_bare_speed": min(bare) / min(closed),
        "machine": f"{platform.machine()}, {platform.python_version()}, mujoco {mujoco.__version__}",
        "spread_bench_s": [float(np.min(closed)), float(np.max(closed))],
    }
    for key, value in result.items():
        print(f"{key:32s} {value}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
