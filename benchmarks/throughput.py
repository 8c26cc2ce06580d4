"""Closed-loop throughput against bare MuJoCo stepping: per batch, per engine, and for a 1,000-scenario sweep.

Part 1, one batch in one process, for each shipped arm: N scenarios of a controller (AFC and PD;
N = 1, 16, 256; the paper's four disturbance cases in turn, RK4, 1 ms; AFC's c = 0.8, or 0.25 on
the three-link arm, whose stable range ends at c = 0.32) stepped by `BatchRun.run` on each engine
(numpy; compiled, with numba), against bare stepping of the same compiled batch: same start state
(on the path, with the path's joint velocity), same constant disturbances, zero control, joint
limits off (the controlled arm never reaches them; an uncontrolled PUMA would fall onto them and
pay for constraints the closed loop never has), MuJoCo's profiling timers off as in the closed loop
(`mujoco_c.timers_off`), nothing else in the loop. Bare stepping is timed twice: `mj_step` called
from Python (the baseline the goals name) and from a compiled loop (what MuJoCo alone costs); and
once more as the bindings step by default, timers on ("bare_timed", for comparison only). A third ceiling, "MuJoCo's share", runs every MuJoCo call the closed loop
makes (`mj_step`, or for AFC the split step the compiled loop takes so that AFC reads H from the
plant: `mj_step1`, `mj_forwardSkip` from the velocity stage, `mj_checkAcc`, `mj_RungeKutta`; for
arms without the closed form, `mj_kinematics` for the tip, except in the split step, where the next
instant's `mj_step1` places it) from a compiled loop with nothing in
between: the closed loop's limit. Repeats are interleaved and the best of each is kept; within each of the
--repeats rounds the numpy engine runs once (its runs last seconds), then the compiled engine and every
baseline --fast-repeats times, in turn, one sample of each after the other (a one-arm run of theirs lasts
about 0.1 s: timed once a round, AFC on one paper's arm read 0.85 and 1.08 of bare in two runs of
2026-12-24; until 2026-12-25 the compiled engine's samples of a round came all before the baselines', so
that a slow spell of the shared machine could fall on one side only). The machine is shared and noisy, so read the
ratios. Compile time is not in these figures (the compiled loop is loaded from numba's cache;
benchmarks/bench_speed.py reports compile and load times).

Part 2, a sweep on every core: 1,000 ten-second AFC scenarios (c: 10 values x the 4 disturbance
cases x payload_mass_kg: 25 values, RK4, 1 ms) through `run_sweep` with the local executor,
timed end to end (worker start-up, model compilation and result files included), against the
bare-stepping ceiling: the same batches compiled and stepped bare on as many spawned worker
processes (which import no numba: before 2026-12-25 they did, 0.3 s each), also end to end. Interleaved, best of min(repeats, 2). The package's bytecode is written
first, as an install writes it (`installed_bytecode`), so that the workers import it as installed.

    python benchmarks/throughput.py [--repeats 3] [--fast-repeats 5] [--quick]
                                    [--arms two_link,three_link,puma560] [--json benchmarks/throughput.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import platform
import sys
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import mujoco
from installed_bytecode import compile_package

from afc_mujoco.arms.arm import DEFAULT_ARM, SHIPPED_ARMS, Arm, load_arm
from afc_mujoco.arms.reference import closed_form_for
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.disturbances import DisturbanceSet
from afc_mujoco.kernel.law import ENGINE_VARIABLE, HAVE_NUMBA
from afc_mujoco.kernel.mujoco_c import timers_off
from afc_mujoco.paper.table import PAPER_DISTURBANCES
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import BatchRun
from afc_mujoco.sweep.executors import DEFAULT_BATCH_SIZE, Batch, LocalExecutor, largest_first, plan_batches
from afc_mujoco.sweep.parameters import scenarios_of
from afc_mujoco.sweep.run import run_sweep
from afc_mujoco.sweep.spec import build_spec

LOAD_AT_START = os.getloadavg()
GOAL_RATIO = 0.90  # closed loop / bare mj_step from Python, at every batch size (issue: "at MuJoCo's own speed")
GOAL_SWEEP_RATIO = 1 / 1.1  # a 1,000 x 10 s sweep within 1.1x of bare stepping of the same batches
SWEEP_PARAMS = ("c=0.45:0.9:10", "disturbance=none,torque,spring,harmonic", "payload_mass_kg=0:0.6:25")
ARM_C = {"two_link": 0.8, "three_link": 0.25, "puma560": 0.8}  # inside each arm's stable range (README)
ENGINES = ("numpy", "compiled") if HAVE_NUMBA else ("numpy",)


def batch_scenarios(n: int, n_steps: int, arm: Arm, controller: str = "afc") -> list[Scenario]:
    """n scenarios of the controller on the arm at the paper's settings, the four disturbance cases in turn."""
    cases = list(PAPER_DISTURBANCES.values())
    settings = SimulationSettings(duration_s=n_steps * 0.001)
    gains = AFCGains(c=ARM_C.get(arm.name, 0.8)) if controller == "afc" else PDGains()
    return [Scenario(arm=arm, controller=gains, disturbances=cases[i % len(cases)], simulation=settings)
            for i in range(n)]


def _bare_start(run: BatchRun) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The batch's model with joint limits off, and an MjData at the closed loop's start."""
    model = run.batch.model
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    data = mujoco.MjData(model)
    run.batch.reshape(data.qpos)[:] = run.reference.q[0]
    run.batch.reshape(data.qvel)[:] = run.reference.qd[0]
    DisturbanceSet([s.disturbances for s in run.scenarios], run.batch, data).start()  # the constant torques
    mujoco.mj_forward(model, data)
    return model, data


def bare_step_time(run: BatchRun, *, timed: bool = False) -> float:
    """Seconds of n_steps bare mj_step from Python of run's compiled batch (same start, constant disturbances),
    MuJoCo's profiling timers off as in the closed loop, or on (timed: as the bindings step by default)."""
    model, data = _bare_start(run)
    with contextlib.nullcontext() if timed else timers_off():
        start = time.perf_counter()
        for _ in range(run.settings.n_steps):
            mujoco.mj_step(model, data)
        elapsed = time.perf_counter() - start
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return elapsed


def share_start(run: BatchRun, controller: str) -> tuple[mujoco.MjModel, mujoco.MjData, tuple[int, int, bool, bool]]:
    """The batch's bare start (`_bare_start`) and the arguments before n_steps of `mujoco_share` for it."""
    model, data = _bare_start(run)
    split = controller == "afc"  # the tip of an arm without the closed form: placed by the next mj_step1
    tip = closed_form_for(run.arm, run.scenarios[0].followed) is None and not split
    return model, data, (model._address, data._address, split, tip)


def compiled_ceilings(run: BatchRun, controller: str) -> tuple[float, float]:
    """Seconds of bare mj_step from a compiled loop, and of every MuJoCo call the closed loop makes."""
    from compiled_ceilings import bare_steps, mujoco_share  # here: the bare ceiling's workers import no numba

    with timers_off():
        model, data = _bare_start(run)
        bare_steps(model._address, data._address, 2)
        start = time.perf_counter()
        bare_steps(model._address, data._address, run.settings.n_steps)
        bare = time.perf_counter() - start
        model, data, arguments = share_start(run, controller)
        mujoco_share(*arguments, 2)
        start = time.perf_counter()
        mujoco_share(*arguments, run.settings.n_steps)
        share = time.perf_counter() - start
    model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return bare, share


def timed_closed_loop(scenarios: list[Scenario], engine: str, samples: list[float]) -> BatchRun:
    """The scenarios' closed loop run on the engine, its seconds appended to samples; every arm must stay stable."""
    run = BatchRun(scenarios, engine=engine)
    start = time.perf_counter()
    results = run.run()
    samples.append(time.perf_counter() - start)
    assert run.engine_used == engine
    if not all(r.stable for r in results):  # a batch whose arms stop early would time nothing
        raise SystemExit(f"{type(scenarios[0].controller).__name__} on {scenarios[0].arm.name}, {len(scenarios)} arms, "
                         f"{engine}: not every scenario is stable")
    return run


def per_batch(sizes: list[int], repeats: int, fast_repeats: int, quick: bool, arm: Arm,
              controller: str) -> list[dict[str, object]]:
    """Per batch size: µs per arm-step of each engine and each baseline (best of its samples), and their ratios."""
    rows: list[dict[str, object]] = []
    for n in sizes:
        n_steps = int(min(20_000, max(1_000, 500_000 // n)) // (4 if quick else 1))
        times: dict[str, list[float]] = {name: [] for name in (*ENGINES, "bare", "bare_compiled", "mujoco_share",
                                                                  "bare_timed")}
        if HAVE_NUMBA:  # compile (or load from the cache) before timing: compile time is bench_speed.py's
            BatchRun(batch_scenarios(n, 10, arm, controller), engine="compiled").run()
        for _ in range(repeats):
            run = timed_closed_loop(batch_scenarios(n, n_steps, arm, controller), "numpy", times["numpy"])
            for _ in range(fast_repeats):  # each sample of the compiled engine next to one of each baseline
                if HAVE_NUMBA:
                    run = timed_closed_loop(batch_scenarios(n, n_steps, arm, controller), "compiled",
                                            times["compiled"])
                times["bare"].append(bare_step_time(run))
                times["bare_timed"].append(bare_step_time(run, timed=True))
                if HAVE_NUMBA:
                    bare_compiled, share = compiled_ceilings(run, controller)
                    times["bare_compiled"].append(bare_compiled)
                    times["mujoco_share"].append(share)
        arm_steps = n * n_steps
        us = {name: 1e6 * min(t) / arm_steps for name, t in times.items() if t}
        row: dict[str, object] = {"arm": arm.name, "controller": controller, "arms": n, "steps": n_steps,
                                  "us_per_arm_step": us}
        row["over_bare"] = {engine: us["bare"] / us[engine] for engine in ENGINES}
        row["over_bare_timed"] = {engine: us["bare_timed"] / us[engine] for engine in ENGINES}
        if HAVE_NUMBA:
            row["compiled_over_bare_compiled"] = us["bare_compiled"] / us["compiled"]
            row["compiled_over_mujoco_share"] = us["mujoco_share"] / us["compiled"]
        rows.append(row)
        ratios = " ".join(f"{engine} {ratio:.2f}" for engine, ratio in row["over_bare"].items())  # type: ignore[attr-defined]
        print(f"  {arm.name:10s} {controller:3s} {n:4d} arms x {n_steps:6d} steps [us/arm-step]: "
              + " ".join(f"{name} {value:.2f}" for name, value in us.items())
              + f" | /bare: {ratios}"
              + (f" | compiled/MuJoCo's share {row['compiled_over_mujoco_share']:.2f}" if HAVE_NUMBA else ""),
              flush=True)
    return rows


def _bare_batch(batch: Batch) -> int:
    run = BatchRun(list(batch.scenarios))
    bare_step_time(run)
    return batch.arm_steps


def sweep_vs_ceiling(workers: int, duration_s: float, repeats: int) -> dict[str, object]:
    """The sweep end to end on each engine (its workers inherit AFC_MUJOCO_ENGINE) and the bare ceiling."""
    params = [*SWEEP_PARAMS, f"duration_s={duration_s}"]
    spec = build_spec(params=params)
    scenarios = scenarios_of(spec.points())
    batches = plan_batches(scenarios, batch_size=DEFAULT_BATCH_SIZE, workers=workers)
    arm_steps = sum(b.arm_steps for b in batches)
    sweep_walls: dict[str, list[float]] = {engine: [] for engine in ENGINES}
    bare_walls: list[float] = []
    asked = os.environ.get(ENGINE_VARIABLE)
    for _ in range(repeats):  # interleaved: a burst of other load hits both sides alike
        for engine in ENGINES:
            os.environ[ENGINE_VARIABLE] = engine
            with tempfile.TemporaryDirectory() as folder:
                start = time.perf_counter()
                outcome = run_sweep(spec, Path(folder) / "sweep", executor=LocalExecutor(workers), draw=False)
                sweep_walls[engine].append(time.perf_counter() - start)
        start = time.perf_counter()
        with multiprocessing.get_context("spawn").Pool(min(workers, len(batches))) as pool:
            pool.map(_bare_batch, largest_first(batches), chunksize=1)
        bare_walls.append(time.perf_counter() - start)
    if asked is None:
        os.environ.pop(ENGINE_VARIABLE, None)
    else:
        os.environ[ENGINE_VARIABLE] = asked
    best = {engine: min(t) for engine, t in sweep_walls.items()}
    bare_wall = min(bare_walls)
    result: dict[str, object] = {
        "scenarios": len(scenarios),
        "duration_s": duration_s,
        "batches": len(batches),
        "batch_size": DEFAULT_BATCH_SIZE,
        "workers": workers,
        "arm_steps": arm_steps,
        "stable": outcome.scenarios_stable,
        "sweep_wall_s": best,
        "sweep_arm_steps_per_s": {engine: arm_steps / wall for engine, wall in best.items()},
        "bare_wall_s": bare_wall,
        "bare_arm_steps_per_s": arm_steps / bare_wall,
        "sweep_over_bare": {engine: bare_wall / wall for engine, wall in best.items()},
        "scenario_seconds_per_s_per_core": {engine: len(scenarios) * duration_s / wall / workers
                                            for engine, wall in best.items()},
        "spread_sweep_wall_s": {engine: [min(t), max(t)] for engine, t in sweep_walls.items()},
        "spread_bare_wall_s": [min(bare_walls), max(bare_walls)],
        "command": "afc-mujoco [--engine E] sweep " + " ".join(f"-p {p}" for p in params),
    }
    print(f"  {len(scenarios)} scenarios x {duration_s:g} s in {len(batches)} batches on {workers} workers: "
          + ", ".join(f"{engine} {wall:.1f} s (sweep/bare {bare_wall / wall:.2f})" for engine, wall in best.items())
          + f"; bare {bare_wall:.1f} s ({arm_steps / bare_wall / 1e6:.2f} M arm-steps/s)", flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--fast-repeats", type=int, default=5,
                        help="samples per repeat of the compiled engine and each baseline (short runs: noisier)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--quick", action="store_true", help="shorter runs (2 s sweep scenarios)")
    parser.add_argument("--arms", default=",".join(SHIPPED_ARMS), help="arms of part 1, comma-separated")
    parser.add_argument("--no-sweep", action="store_true", help="part 1 only")
    parser.add_argument("--no-per-batch", action="store_true", help="part 2 only")
    parser.add_argument("--json", type=Path, default=Path(__file__).with_name("throughput.json"))
    args = parser.parse_args()
    bytecode = compile_package()  # the sweep's worker processes then import it as from an installed package

    print(f"one batch, one process (closed loop on {', '.join(ENGINES)} vs bare mj_step of the same batch):")
    # PD with the paper's gains holds only the paper's arm (README: the gains do not carry over)
    arms = [] if args.no_per_batch else args.arms.split(",")
    rows = [row for name in arms for controller in (("afc", "pd") if name == DEFAULT_ARM else ("afc",))
            for row in per_batch([1, 16, 256], args.repeats, args.fast_repeats, args.quick, load_arm(name), controller)]
    sweep = None
    if not args.no_sweep:
        print("a 1,000-scenario sweep on every core (vs the same batches stepped bare):")
        sweep = sweep_vs_ceiling(args.workers, 2.0 if args.quick else 10.0, max(1, min(args.repeats, 2)))
    best = ENGINES[-1]
    goals = {f"{row['controller']} on {row['arm']} at {row['arms']} arms: {best}/bare >= {GOAL_RATIO}":
             row["over_bare"][best] >= GOAL_RATIO for row in rows}  # type: ignore[index]
    if sweep is not None:
        goals[f"1,000 x {sweep['duration_s']:g} s sweep within 1.1x of bare stepping ({best})"] = \
            sweep["sweep_over_bare"][best] >= GOAL_SWEEP_RATIO  # type: ignore[index]
    for text, met in goals.items():
        print(f"{'MET ' if met else 'MISS'}  {text}")
    result = {
        "what": "closed-loop arm-steps per second, per engine, against bare mj_step of the same batches",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
                   f"mujoco {mujoco.__version__}" + (f", numba {version('numba')}" if HAVE_NUMBA else ""),
        "load_average_at_start": list(LOAD_AT_START),
        "package_bytecode_compiled_first": bytecode,
        "repeats": args.repeats,
        "fast_repeats": args.fast_repeats,
        "quick": args.quick,
        "per_batch": rows,
        "arm_c": ARM_C,
        "sweep": sweep,
        "goals": goals,
    }
    args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {args.json}")
    sys.exit(0)


if __name__ == "__main__":
    main()
