"""What does recording add to `afc-mujoco bench`? The wall-time ratio, recorded over not recorded, per engine.

1. End to end (the headline): `afc-mujoco --engine E bench` against `afc-mujoco --engine E bench
   --no-record`, each a fresh process (starting its recording process, which imports rerun, as a
   user's command does), --cli pairs per engine, alternating which goes first; wall time, and the
   CPU time of the command and its recording process (what the two share the machine's cores with).
2. In one process: bench's eight cases (10 s, RK4, 1 ms, one batch) the way the command runs
   them: simulate and write results.json; when recording, hand the traces block by block to the
   recording process while the batch runs (`StreamedRecording`, `simulate(..., on_block=...)`) and
   wait for it to finish recording.rrd before results.json is written; --repeats pairs per
   engine. As a Python process that records several runs does, these runs reuse the recording
   process of a warm-up, with rerun imported. The overhead is split into its parts: what the
   simulation takes longer (keeping and handing over the traces, and sharing the machine with the
   recording process) and what is left to wait for when the simulation has ended.
3. The floor (with --floor pairs): `afc-mujoco --engine E bench --no-record` alone, against the same
   beside a process that only burns, on the other core, as much CPU time as recording added in 1.
   (the median difference of the CPU times). No recording can cost less than this on a machine
   whose cores slow each other down: it is what the second core costs, not what rerun does.

The overhead is the median over the pairs of recorded / not recorded − 1. The two runs of a pair
run back to back (which goes first alternates), so that a change of the shared host's speed from
one pair to the next cancels out (within one run of 2026-12-22 the plain command took 1.5 to 4.1 s);
median(recorded) / median(not recorded) − 1, which mixes pairs, is reported beside it
(overhead_ratio_of_medians), with the ratio of the minima. The machine is shared: a pair during
which other processes used more than FOREIGN_CPU_S of CPU (/proc/stat's busy time less this
process's and its children's) is measured again, and how many were is in the result. The compiled
engine's machine code comes from numba's cache, warmed by a first command of each kind; the
package's bytecode is written first, as an install writes it (`installed_bytecode`).

    python benchmarks/recording_overhead.py [--cli 7] [--repeats 5] [--floor 7] [--engines numpy,compiled]
        [--json benchmarks/recording_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
from installed_bytecode import compile_package

from afc_mujoco import __version__
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.kernel.law import ENGINE_VARIABLE, HAVE_NUMBA
from afc_mujoco.paper.bench import RunReport, bench_scenarios, paper_record, write_results
from afc_mujoco.recording import RECORDING_FILE, StreamedRecording
from afc_mujoco.sim.scenario import SimulationSettings
from afc_mujoco.sim.simulation import simulate

ENGINES = ("numpy", "compiled") if HAVE_NUMBA else ("numpy",)
FOREIGN_CPU_S = 0.1  # [s] of other processes' CPU time during a pair that has it measured again
MAX_TRIES = 20  # per pair: then it is kept, and counted as disturbed
BURN = "import sys, time\nstart = time.process_time()\nwhile time.process_time() - start < float(sys.argv[1]): pass"
IMPORT_RERUN = ("import time; t = time.perf_counter(); import rerun; "
                "print(time.perf_counter() - t, rerun.__version__)")


def busy_cpu_s() -> float:
    """CPU time [s] every process of the machine has used since boot (Linux), or 0."""
    try:
        with open("/proc/stat") as stat:
            ticks = [int(x) for x in stat.readline().split()[1:]]
    except OSError:
        return 0.0
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # all but idle and iowait


def own_cpu_s() -> float:
    """CPU time [s] of this process and its children: those that ended, and those still running (a
    kept recording process), as /proc shows them."""
    own, ended = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    running = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        if int(fields[1]) == os.getpid():  # the parent; then utime and stime in ticks
            running += int(fields[11]) + int(fields[12])
    return own.ru_utime + own.ru_stime + ended.ru_utime + ended.ru_stime + running / os.sysconf("SC_CLK_TCK")


class Pairs:
    """Pairs (not recorded, recorded) of a measurement, alternating which goes first, each measured
    again while other processes used more than FOREIGN_CPU_S during it."""

    def __init__(self) -> None:
        self.runs: dict[bool, list[tuple[float, ...]]] = {False: [], True: []}  # (total [s], parts ...)
        self.redone = self.disturbed = 0

    def measure(self, count: int, once: Callable[[bool], tuple[float, ...]], label: str) -> None:
        for i in range(count):
            for _ in range(MAX_TRIES):
                busy, own = busy_cpu_s(), own_cpu_s()
                got = {record: once(record) for record in ((False, True) if i % 2 == 0 else (True, False))}
                foreign = busy_cpu_s() - busy - (own_cpu_s() - own)
                if foreign <= FOREIGN_CPU_S:
                    break
                self.redone += 1
                print(f"  ({foreign:.2f} s of other processes' CPU: again)", flush=True)
            else:
                self.disturbed += 1
            for record, times in got.items():
                self.runs[record].append(times)
            print(f"  {label}: plain {got[False][0]:.3f} s, recorded {got[True][0]:.3f} s", flush=True)

    def median(self, record: bool, part: int = 0) -> float:
        return statistics.median(times[part] for times in self.runs[record])

    def summary(self) -> dict[str, object]:
        plain, recorded = self.median(False), self.median(True)
        pairs = zip(self.runs[False], self.runs[True], strict=True)
        return {"plain_s": plain, "recorded_s": recorded,
                "overhead_ratio": statistics.median(r[0] / p[0] - 1 for p, r in pairs),
                "overhead_ratio_of_medians": recorded / plain - 1,
                "overhead_ratio_of_minima": min(t[0] for t in self.runs[True]) / min(t[0] for t in self.runs[False]) - 1,
                "plain_runs_s": [round(t[0], 4) for t in self.runs[False]],
                "recorded_runs_s": [round(t[0], 4) for t in self.runs[True]],
                "pairs_measured_again": self.redone, "pairs_disturbed": self.disturbed}


def cli_once(out: Path, engine: str, record: bool) -> tuple[float, float]:
    """`afc-mujoco --engine E bench` in a fresh process, end to end: (wall time, CPU time of the
    command and of its recording process) [s]."""
    command = [sys.executable, "-m", "afc_mujoco", "--engine", engine, "bench", "--overwrite", "--out", str(out)]
    start, cpu = time.perf_counter(), own_cpu_s()
    subprocess.run(command + ([] if record else ["--no-record"]), check=True, capture_output=True)
    return time.perf_counter() - start, own_cpu_s() - cpu


def beside_burner_once(out: Path, engine: str, burn_cpu_s: float, burning: bool) -> tuple[float, float]:
    """`afc-mujoco --engine E bench --no-record` in a fresh process, alone or beside a process that burns
    burn_cpu_s of CPU, started just before it (as the recording process is): (wall time, CPU time) [s]."""
    command = [sys.executable, "-m", "afc_mujoco", "--engine", engine, "bench", "--no-record", "--overwrite",
               "--out", str(out)]
    start, cpu = time.perf_counter(), own_cpu_s()
    burner = subprocess.Popen([sys.executable, "-c", BURN, str(burn_cpu_s)]) if burning else None
    subprocess.run(command, check=True, capture_output=True)
    elapsed = time.perf_counter() - start
    if burner is not None:
        burner.wait()
    return elapsed, own_cpu_s() - cpu


def bench_once(out: Path, record: bool) -> tuple[float, float, float]:
    """One `bench` as the command runs it, in this process: (total, simulation, wait after it) [s]."""
    scenarios = bench_scenarios(AFCGains(), PDGains(), SimulationSettings())
    start = time.perf_counter()
    if record:  # as the command does it (cli.app._simulate_and_write)
        with StreamedRecording(out / RECORDING_FILE, scenarios, command="bench") as recording:
            started = time.perf_counter()
            results = simulate(scenarios, on_block=recording.add)
            simulated = time.perf_counter()
            recording.finish(results, paper_record)
            finished = time.perf_counter()
            write_results(RunReport(results=results, wall_time_s=simulated - started), out, claims=True)
    else:
        started = start
        results = simulate(scenarios)
        simulated = finished = time.perf_counter()
        write_results(RunReport(results=results, wall_time_s=simulated - started), out, claims=True)
    return time.perf_counter() - start, simulated - started, finished - simulated


def engine_result(engine: str, out: Path, cli: int, repeats: int, floor: int) -> dict[str, object]:
    """The three measurements on one engine."""
    print(f"{engine}:", flush=True)
    for record in (False, True):  # warm-up: numba's cache, the file system
        cli_once(out, engine, record)
    end_to_end = Pairs()
    end_to_end.measure(cli, lambda record: cli_once(out, engine, record), "end to end")
    burn_cpu_s = max(0.0, end_to_end.median(True, 1) - end_to_end.median(False, 1))
    beside = Pairs()
    beside.measure(floor, lambda burning: beside_burner_once(out, engine, burn_cpu_s, burning),
                   f"floor (alone / beside {burn_cpu_s:.2f} s of CPU burnt)")
    os.environ[ENGINE_VARIABLE] = engine  # simulate's engine in this process
    for record in (False, True):
        bench_once(out, record)
    in_process = Pairs()
    in_process.measure(repeats, lambda record: bench_once(out, record), "in one process")
    del os.environ[ENGINE_VARIABLE]
    return {"end_to_end": {**end_to_end.summary(), "plain_cpu_s": end_to_end.median(False, 1),
                           "recorded_cpu_s": end_to_end.median(True, 1)},
            "floor": {**beside.summary(), "burnt_cpu_s": burn_cpu_s},
            "in_process": {**in_process.summary(),
                           "simulation_extra_s": in_process.median(True, 1) - in_process.median(False, 1),
                           "wait_after_simulation_s": in_process.median(True, 2)},
            "recording_bytes": (out / RECORDING_FILE).stat().st_size}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cli", type=int, default=7, help="end-to-end pairs of processes per engine (default 7)")
    parser.add_argument("--repeats", type=int, default=5, help="in-process pairs per engine (default 5)")
    parser.add_argument("--floor", type=int, default=7, help="pairs alone / beside a CPU burner per engine (default 7)")
    parser.add_argument("--engines", default=",".join(ENGINES), help=f"comma-separated (default {','.join(ENGINES)})")
    parser.add_argument("--json", type=Path, default=Path(__file__).with_suffix(".json"),
                        help="where to write the result (default: beside this script)")
    args = parser.parse_args()

    bytecode = compile_package()  # the commands below then import it as from an installed package
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder:
        engines = {engine: engine_result(engine, Path(folder), args.cli, args.repeats, args.floor)
                   for engine in args.engines.split(",")}
    imports = [subprocess.run([sys.executable, "-c", IMPORT_RERUN], check=True, capture_output=True,
                              text=True).stdout.split() for _ in range(3)]
    result = {
        "what": "afc-mujoco bench (8 cases, 10 s, RK4, 1 ms), recording vs --no-record",
        "command": " ".join(["python benchmarks/recording_overhead.py", *sys.argv[1:]]),
        "engines": engines,
        "import_rerun_s": statistics.median(float(i[0]) for i in imports),
        "foreign_cpu_limit_s": FOREIGN_CPU_S,
        "package_bytecode_compiled_first": bytecode,
        "load_average_before": list(load_before),
        "versions": {"afc_mujoco": __version__, "mujoco": mujoco.__version__, "rerun": imports[0][1],
                     "python": platform.python_version()},
        "machine": {"platform": platform.platform(), "processor": platform.machine(), "cpus": os.cpu_count()},
    }
    for engine, measured in engines.items():
        e2e, one, floor = measured["end_to_end"], measured["in_process"], measured["floor"]
        print(f"{engine}: end to end {e2e['plain_s']:.3f} s -> {e2e['recorded_s']:.3f} s, "
              f"overhead {100 * e2e['overhead_ratio']:.1f} % (of the medians "
              f"{100 * e2e['overhead_ratio_of_medians']:.1f} %; CPU {e2e['plain_cpu_s']:.2f} s -> "
              f"{e2e['recorded_cpu_s']:.2f} s); floor {100 * floor['overhead_ratio']:.1f} % (beside "
              f"{floor['burnt_cpu_s']:.2f} s of CPU burnt); in one process {one['plain_s']:.3f} s -> "
              f"{one['recorded_s']:.3f} s, {100 * one['overhead_ratio']:.1f} % (simulation "
              f"{1e3 * one['simulation_extra_s']:+.0f} ms, then {1e3 * one['wait_after_simulation_s']:.0f} ms)")
    temporary = args.json.with_name(f".{args.json.name}.partial")
    temporary.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(temporary, args.json)  # never a half-written result
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
