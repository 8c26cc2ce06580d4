"""How fast is `afc-mujoco bench`, against bare MuJoCo stepping of the same model, on each engine?

1. In one process: bench's batch (the paper's eight cases, one batch of eight arms, 10 s, RK4,
   1 ms; model compilation included) through `BatchRun` on each engine, against bare `mj_step`
   of the same compiled model for the same number of steps; best of --repeats.
2. End to end: the command `afc-mujoco bench` (with its recording, and with --no-record) as a new
   process on each engine, against a new process that only loads the same model (saved as .mjb)
   and bare-steps the same work (`python -c "import mujoco; ..."`); interleaved, best of --repeats.
   Bare stepping has MuJoCo's profiling timers off, as the closed loop has (`mujoco_c.timers_off`).
   The compiled engine's machine code comes from numba's cache (warmed first).
   The package's bytecode is written first, as an install writes it (`installed_bytecode`).
3. Compilation: `afc-mujoco --engine compiled bench --no-record` with an empty cache folder (every
   loop compiled) against the same with the warm cache; the difference is the one-time compile.

    python benchmarks/bench_speed.py [--repeats 5] [--json benchmarks/bench_speed.json]

The machine is shared and noisy: compare the ratios, not the absolute times.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
from installed_bytecode import compile_package

from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.kernel.law import HAVE_NUMBA
from afc_mujoco.kernel.mujoco_c import timers_off
from afc_mujoco.paper.bench import bench_scenarios
from afc_mujoco.sim.scenario import SimulationSettings
from afc_mujoco.sim.simulation import BatchRun

ENGINES = ("numpy", "compiled") if HAVE_NUMBA else ("numpy",)
GOAL_END_TO_END = 1.2  # bench within 1.2x of a process that loads the model and bare-steps the same work
BARE_PROCESS = """
import ctypes, sys, mujoco
from pathlib import Path
library = ctypes.CDLL(str(sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))[0]))
ctypes.c_void_p.in_dll(library, "mjcb_time").value = None  # MuJoCo's profiling timers off, as in afc-mujoco's loop
model = mujoco.MjModel.from_binary_path(sys.argv[1])
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
for _ in range(int(sys.argv[2])):
    mujoco.mj_step(model, data)
"""


def in_process(repeats: int) -> dict[str, object]:
    settings = SimulationSettings()
    scenarios = bench_scenarios(AFCGains(), PDGains(), settings)
    n_arms, n_steps = len(scenarios), settings.n_steps
    closed: dict[str, list[float]] = {engine: [] for engine in ENGINES}
    bare: list[float] = []
    for _ in range(repeats):
        for engine in ENGINES:
            start = time.perf_counter()
            run = BatchRun(scenarios, engine=engine)  # model compilation is part of what `bench` costs
            run.run()
            closed[engine].append(time.perf_counter() - start)
        model = run.batch.model
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with timers_off():  # as in the closed loop
            start = time.perf_counter()
            for _ in range(n_steps):
                mujoco.mj_step(model, data)
            bare.append(time.perf_counter() - start)
    arm_steps = n_arms * n_steps
    return {
        "bench_simulation_s": {engine: min(t) for engine, t in closed.items()},
        "bare_mj_step_s": min(bare),
        "bare_arm_steps_per_s": arm_steps / min(bare),
        "closed_loop_over_bare": {engine: min(bare) / min(t) for engine, t in closed.items()},
    }


def _wall(command: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def end_to_end(repeats: int, folder: Path) -> dict[str, object]:
    settings = SimulationSettings()
    run = BatchRun(bench_scenarios(AFCGains(), PDGains(), settings))
    model_file = folder / "bench.mjb"
    mujoco.mj_saveModel(run.batch.model, str(model_file), None)
    bare_command = [sys.executable, "-c", BARE_PROCESS, str(model_file), str(settings.n_steps)]
    env = dict(os.environ)
    cli = [sys.executable, "-m", "afc_mujoco"]
    variants = {f"{engine}{suffix}": [*cli, "--engine", engine, "bench", *extra, "--out"]
                for engine in ENGINES for suffix, extra in (("", []), (" --no-record", ["--no-record"]))}
    for j, command in enumerate(variants.values()):  # warm: numba's cache, the OS's file cache
        _wall([*command, str(folder / f"warm-{j}")], env)
    walls: dict[str, list[float]] = {name: [] for name in (*variants, "bare process")}
    for i in range(repeats):
        walls["bare process"].append(_wall(bare_command, env))
        for name, command in variants.items():
            walls[name].append(_wall([*command, str(folder / f"out-{i}-{len(walls[name])}-{name.replace(' ', '')}")], env))
    best = {name: min(t) for name, t in walls.items()}
    return {
        "wall_s": best,
        "spread_s": {name: [min(t), max(t)] for name, t in walls.items()},
        "over_bare_process": {name: best[name] / best["bare process"] for name in variants},
        "bare_command": "python -c '<load bench.mjb, profiling timers off, mj_forward, 10,000 x mj_step>'",
    }


def compile_time(folder: Path) -> dict[str, float]:
    command = [sys.executable, "-m", "afc_mujoco", "--engine", "compiled", "bench", "--no-record", "--out"]
    cache = folder / "cache"
    cold = _wall([*command, str(folder / "cold")], {**os.environ, "AFC_MUJOCO_CACHE": str(cache)})
    warm = min(_wall([*command, str(folder / f"warm-compiled-{i}")], {**os.environ, "AFC_MUJOCO_CACHE": str(cache)})
               for i in range(2))
    return {"cold_cache_s": cold, "warm_cache_s": warm, "compile_s": cold - warm}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    args = parser.parse_args()
    bytecode = compile_package()  # the commands below then import it as from an installed package
    with tempfile.TemporaryDirectory() as temporary:
        folder = Path(temporary)
        result: dict[str, object] = {
            "what": "bench's eight cases, 10 s at 1 ms RK4, one batch of 8 arms",
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
                       f"mujoco {mujoco.__version__}",
            "repeats": args.repeats,
            "load_average_at_start": list(os.getloadavg()),
            "package_bytecode_compiled_first": bytecode,
            "in_process": in_process(args.repeats),
            "end_to_end": end_to_end(args.repeats, folder),
        }
        if HAVE_NUMBA:
            result["compilation"] = compile_time(folder)
    ratios = result["end_to_end"]["over_bare_process"]  # type: ignore[index]
    result["goal"] = {f"{name}: bench within {GOAL_END_TO_END}x of the bare process": ratio <= GOAL_END_TO_END
                      for name, ratio in ratios.items()}
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
