"""What the compiled engine's start costs a new process: numba's import and the cached loop's load, with and without scipy.

In new processes, alternated, best of --repeats by total: the package's imports; `import numba`; the
first `BatchRun.run` of a one-arm AFC batch (the harmonic force, 10 steps) on the compiled engine,
whose loop numba loads from its cache (the script runs it once first, so that it is there): numba
then imports the registries of its numpy functions, and with them scipy.linalg where scipy is
installed (it checks for a BLAS as it imports its array functions); and a second run of the same
batch in that process (the loop in memory). Once with scipy importable, once with it blocked (an
import hook makes it missing, as on an install of afc-mujoco[fast] alone, which does not need it).

    python benchmarks/engine_start.py [--repeats 5] [--json benchmarks/engine_start.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from installed_bytecode import compile_package

CHILD = r"""
import importlib.abc, json, sys, time
if sys.argv[1] == "blocked":
    class NoScipy(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name == "scipy" or name.startswith("scipy."):
                raise ImportError("scipy blocked by engine_start.py")
    sys.meta_path.insert(0, NoScipy())
t0 = time.perf_counter()
from afc_mujoco.sim.simulation import BatchRun
from afc_mujoco.sweep.parameters import scenarios_of
from afc_mujoco.sweep.spec import build_spec
t1 = time.perf_counter()
import numba
t2 = time.perf_counter()
scenarios = scenarios_of(build_spec(params=["afc.c=0.8", "disturbance=harmonic", "duration_s=0.01"]).points())
t3 = time.perf_counter()
run = BatchRun(scenarios, engine="compiled")
run.run()
t4 = time.perf_counter()
BatchRun(scenarios, engine="compiled").run()
t5 = time.perf_counter()
assert run.engine_used == "compiled"
print(json.dumps({"package imports": t1 - t0, "import numba": t2 - t1, "first run (loop loaded)": t4 - t3,
                  "second run (loop in memory)": t5 - t4, "scipy imported": "scipy" in sys.modules}))
"""
PHASES = ("package imports", "import numba", "first run (loop loaded)", "second run (loop in memory)")


def sample(scipy: str) -> dict[str, float]:
    """One new process's phase times [s], scipy 'importable' or 'blocked'."""
    done = subprocess.run([sys.executable, "-c", CHILD, scipy], capture_output=True, text=True, check=True)
    times = json.loads(done.stdout)
    if times.pop("scipy imported") != (scipy == "importable"):
        raise SystemExit(f"engine_start: scipy {scipy}, but the child says otherwise: {done.stdout}")
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    compile_package()  # as an install writes it: the processes import bytecode, not source
    try:
        import scipy  # noqa: F401
    except ImportError:
        raise SystemExit("engine_start: scipy is not installed here, so there is nothing to compare "
                         "(pip install scipy, or the test extra)") from None
    sample("importable")  # the loop into numba's cache, and the files into the page cache
    samples: dict[str, list[dict[str, float]]] = {"importable": [], "blocked": []}
    for _ in range(args.repeats):
        for scipy_state in samples:
            samples[scipy_state].append(sample(scipy_state))
    best = {state: min(runs, key=lambda t: sum(t.values())) for state, runs in samples.items()}
    for state, times in best.items():
        print(f"scipy {state:10s}: " + ", ".join(f"{phase} {times[phase]:.3f} s" for phase in PHASES))
    result = {
        "what": "a new process's start of the compiled engine, phase by phase [s], best of repeats by total",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average_at_start": list(os.getloadavg()),
        "repeats": args.repeats,
        "best": best,
        "all": samples,
    }
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
