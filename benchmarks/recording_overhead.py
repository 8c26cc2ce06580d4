"""What does recording add to `afc-mujoco bench`? The wall-time ratio, recorded over not recorded.

In one process, runs bench's eight cases (10 s, RK4, 1 ms, one batch) the way the command does:
simulate and write results.json; when recording, hand the traces block by block to the recording
process while the batch runs (`StreamedRecording`, `simulate(..., on_block=...)`) and wait for it
to finish recording.rrd before results.json is written. The two are alternated, several times
each, after one warm-up of both. As a Python process that records several runs does, these runs
reuse the recording process of the warm-up, with rerun imported: what one process pays once (it
used to pay `import rerun` once) is in the end-to-end numbers. The overhead is median(recorded) /
median(not recorded) − 1, split into its parts: what the simulation takes longer (handing over
the blocks, and sharing the machine with the recording process) and what is left to wait for
when the simulation has ended. Separately it measures the import of rerun, which a fresh
recording process does while the simulation runs (`--no-record` never imports it), and, with
--cli, the two commands end to end in fresh processes (each starting its recording process).
The machine is shared and noisy: read the ratio, not the absolute times, and run it when
`uptime` shows no other load.

    python benchmarks/recording_overhead.py [--repeats 9] [--cli 3] [--json benchmarks/recording_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from afc_mujoco import __version__
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.paper.bench import RunReport, bench_scenarios, paper_record, write_results
from afc_mujoco.recording import RECORDING_FILE, StreamedRecording
from afc_mujoco.sim.scenario import SimulationSettings
from afc_mujoco.sim.simulation import simulate

IMPORT_RERUN = ("import time; t = time.perf_counter(); import rerun; "
                "print(time.perf_counter() - t, rerun.__version__)")


def bench_once(out: Path, *, record: bool) -> tuple[float, float, float, float]:
    """One `bench` as the command runs it: (total, process start, simulation, wait after it) [s]."""
    scenarios = bench_scenarios(AFCGains(), PDGains(), SimulationSettings())
    start = time.perf_counter()
    if record:  # as the command does it (cli._simulate_and_write)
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
    return time.perf_counter() - start, started - start, simulated - started, finished - simulated


def cli_once(out: Path, *, record: bool) -> float:
    """`afc-mujoco bench` in a fresh process, end to end [s]."""
    command = [sys.executable, "-m", "afc_mujoco", "bench", "--overwrite", "--out", str(out)]
    start = time.perf_counter()
    subprocess.run(command + ([] if record else ["--no-record"]), check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="in-process pairs (default 9)")
    parser.add_argument("--cli", type=int, default=3, help="end-to-end pairs of processes (0: skip)")
    parser.add_argument("--json", type=Path, default=Path(__file__).with_suffix(".json"),
                        help="where to write the result (default: beside this script)")
    args = parser.parse_args()

    load_before = os.getloadavg()
    runs: dict[bool, list[tuple[float, float, float, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        bench_once(out, record=False)  # warm-up: caches, first-touch of the file system
        bench_once(out, record=True)
        for i in range(args.repeats):
            for record in ((False, True) if i % 2 == 0 else (True, False)):
                runs[record].append(total := bench_once(out, record=record))
                detail = f" (simulation {total[2]:.3f} s, then {total[3] * 1e3:.0f} ms)" if record else ""
                print(f"  {'recorded' if record else 'plain   '} {total[0]:.3f} s{detail}", flush=True)
        imports = [subprocess.run([sys.executable, "-c", IMPORT_RERUN], check=True, capture_output=True,
                                  text=True).stdout.split() for _ in range(3)]
        cli: dict[bool, list[float]] = {False: [], True: []}
        for i in range(args.cli):
            for record in ((False, True) if i % 2 == 0 else (True, False)):
                cli[record].append(cli_once(out, record=record))
                print(f"  cli {'recorded' if record else 'plain   '} {cli[record][-1]:.3f} s", flush=True)
        size = (out / RECORDING_FILE).stat().st_size

    median = statistics.median
    plain, recorded = median(r[0] for r in runs[False]), median(r[0] for r in runs[True])
    result = {
        "what": "afc-mujoco bench (8 cases, 10 s, RK4, 1 ms), recording vs --no-record",
        "repeats": args.repeats,
        "plain_s": plain,
        "recorded_s": recorded,
        "overhead_ratio": recorded / plain - 1,
        "overhead_ratio_of_minima": min(r[0] for r in runs[True]) / min(r[0] for r in runs[False]) - 1,
        "recording_process": "kept from the warm-up, as in a process that records several runs",
        "start_process_s": median(r[1] for r in runs[True]),
        "simulation_extra_s": median(r[2] for r in runs[True]) - median(r[2] for r in runs[False]),
        "wait_after_simulation_s": median(r[3] for r in runs[True]),
        "recording_bytes": size,
        "import_rerun_s": median(float(i[0]) for i in imports),
        "cli_plain_s": median(cli[False]) if cli[False] else None,
        "cli_recorded_s": median(cli[True]) if cli[True] else None,
        "cli_overhead_ratio": median(cli[True]) / median(cli[False]) - 1 if cli[False] else None,
        "plain_runs_s": [round(r[0], 4) for r in runs[False]],
        "recorded_runs_s": [round(r[0], 4) for r in runs[True]],
        "cli_plain_runs_s": [round(t, 4) for t in cli[False]],
        "cli_recorded_runs_s": [round(t, 4) for t in cli[True]],
        "load_average_before": list(load_before),
        "versions": {"afc_mujoco": __version__, "mujoco": mujoco.__version__, "rerun": imports[0][1],
                     "python": platform.python_version()},
        "machine": {"platform": platform.platform(), "processor": platform.machine(), "cpus": os.cpu_count()},
    }
    print(f"bench, not recorded: {plain:.3f} s   recorded: {recorded:.3f} s   "
          f"overhead {100 * result['overhead_ratio']:.1f} % "
          f"(of minima {100 * result['overhead_ratio_of_minima']:.1f} %)")
    print(f"  of which starting the recording {result['start_process_s'] * 1e3:.0f} ms, "
          f"simulation slower by {result['simulation_extra_s'] * 1e3:.0f} ms, "
          f"waiting after it {result['wait_after_simulation_s'] * 1e3:.0f} ms ({size / 1e6:.1f} MB)")
    print(f"import rerun (in the recording process, while the simulation runs): "
          f"{result['import_rerun_s'] * 1e3:.0f} ms")
    if cli[False]:
        print(f"end to end, `afc-mujoco bench`: --no-record {result['cli_plain_s']:.2f} s, "
              f"recording {result['cli_recorded_s']:.2f} s, overhead {100 * result['cli_overhead_ratio']:.1f} %")
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
