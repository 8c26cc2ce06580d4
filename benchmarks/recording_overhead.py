"""What does recording add to `afc-mujoco bench`? The wall-time ratio, recorded over not recorded.

In one process, runs bench's eight cases (10 s, RK4, 1 ms, one batch) the way the command does
(simulate, write results.json, and when recording also keep the traces and write
recording.rrd), alternating the two, several times each after one warm-up of both. The overhead
is median(recorded) / median(not recorded) − 1, split into its parts: keeping the traces in the
loop, and writing the file. Separately it measures the one-off cost a fresh process pays to
import rerun (which `--no-record` never imports), and, with --cli, the two commands end to end.
The machine is shared and noisy: read the ratio, not the absolute times.

    python benchmarks/recording_overhead.py [--repeats 7] [--cli 3] [--json benchmarks/recording_overhead.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import rerun

from afc_mujoco import __version__
from afc_mujoco.bench import bench_scenarios, run_scenarios, write_results
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.recording import RECORDING_FILE, write_recording
from afc_mujoco.scenario import SimulationSettings

IMPORT_RERUN = "import time; t = time.perf_counter(); import rerun; print(time.perf_counter() - t)"


def bench_once(out: Path, *, record: bool) -> tuple[float, float, float]:
    """One `bench` as the command runs it: (total, simulation, recording write) wall times [s]."""
    scenarios = bench_scenarios(AFCGains(), PDGains(), SimulationSettings())
    start = time.perf_counter()
    report = run_scenarios(scenarios, keep_traces=record)
    written = time.perf_counter()
    if record:
        write_recording(out / RECORDING_FILE, report.results, command="bench")
    writing = time.perf_counter() - written
    write_results(report, out, claims=True)
    return time.perf_counter() - start, report.wall_time_s, writing


def cli_once(out: Path, *, record: bool) -> float:
    """`afc-mujoco bench` in a fresh process, end to end [s]."""
    command = [sys.executable, "-m", "afc_mujoco", "bench", "--out", str(out)]
    start = time.perf_counter()
    subprocess.run(command + ([] if record else ["--no-record"]), check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="in-process pairs (default 7)")
    parser.add_argument("--cli", type=int, default=3, help="end-to-end pairs of processes (0: skip)")
    parser.add_argument("--json", type=Path, default=Path(__file__).with_suffix(".json"),
                        help="where to write the result (default: beside this script)")
    args = parser.parse_args()

    runs: dict[bool, list[tuple[float, float, float]]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        bench_once(out, record=False)  # warm-up: caches, first-touch of the file system
        bench_once(out, record=True)
        for i in range(args.repeats):
            for record in ((False, True) if i % 2 == 0 else (True, False)):
                runs[record].append(bench_once(out, record=record))
                print(f"  {'recorded' if record else 'plain   '} {runs[record][-1][0]:.3f} s", flush=True)
        imports = [float(subprocess.run([sys.executable, "-c", IMPORT_RERUN], check=True, capture_output=True,
                                        text=True).stdout) for _ in range(3)]
        cli: dict[bool, list[float]] = {False: [], True: []}
        for i in range(args.cli):
            for record in ((False, True) if i % 2 == 0 else (True, False)):
                cli[record].append(cli_once(out, record=record))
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
        "keep_traces_s": median(r[1] for r in runs[True]) - median(r[1] for r in runs[False]),
        "write_recording_s": median(r[2] for r in runs[True]),
        "recording_bytes": size,
        "import_rerun_s": median(imports),
        "cli_plain_s": median(cli[False]) if cli[False] else None,
        "cli_recorded_s": median(cli[True]) if cli[True] else None,
        "cli_overhead_ratio": median(cli[True]) / median(cli[False]) - 1 if cli[False] else None,
        "versions": {"afc_mujoco": __version__, "mujoco": mujoco.__version__, "rerun": rerun.__version__,
                     "python": platform.python_version()},
        "machine": {"platform": platform.platform(), "processor": platform.machine()},
    }
    print(f"bench, not recorded: {plain:.3f} s   recorded: {recorded:.3f} s   "
          f"overhead {100 * result['overhead_ratio']:.1f} % "
          f"(of minima {100 * result['overhead_ratio_of_minima']:.1f} %)")
    print(f"  of which keeping traces {result['keep_traces_s'] * 1e3:.0f} ms, "
          f"writing {result['write_recording_s'] * 1e3:.0f} ms ({size / 1e6:.1f} MB)")
    print(f"once per process: import rerun {result['import_rerun_s'] * 1e3:.0f} ms")
    if cli[False]:
        print(f"end to end, `afc-mujoco bench`: --no-record {result['cli_plain_s']:.2f} s, "
              f"recording {result['cli_recorded_s']:.2f} s, overhead {100 * result['cli_overhead_ratio']:.1f} %")
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
