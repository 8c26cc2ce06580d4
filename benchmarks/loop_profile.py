"""Where the compiled closed loop's time goes, by machine code: perf samples of one batch, against MuJoCo's share.

One batch in one process (by default throughput.py's: the paper's arm, AFC, 1, 16 and 256 arms, the
paper's four disturbance cases in turn, RK4, 1 ms; 10⁶ arm-steps each), its loop loaded from numba's cache and stepped
by `BatchRun.run` on the compiled engine; and MuJoCo's share of the same batch (throughput.py's
ceiling: every MuJoCo call the closed loop makes, from a compiled loop, nothing in between). Each
call is sampled by Linux perf (`perf record -e cpu-clock`, attached to this process for that call
only) and its samples sorted by the file the sampled instruction lies in: libmujoco, libm, libc, and
numba's machine code, which lives in memory with no file (perf names it /tmp/perf-PID.map). What of
the closed loop is its own: the samples in the files of the loop's own code (numba's, Python's,
numpy's, numba's helpers), less the same in the share (its own compiled loop of calls), as a fraction
of the loop's samples (a ratio of counts in one run: the host's speed, which moves walls by 10-30 %
between runs here, cancels) and in ns per arm-step of the loop's wall time. The files MuJoCo calls too
(libm's sin and cos, libc's memcpy, the kernel) are given side by side, not split: MuJoCo's own use of
them differs between the two (the share's arms are not controlled; libc's memcmp, for one, read 0.7 %
of the share's samples and 0.05 % of the loop's in a run of 2026-12-25).
Within numba's
machine code of the closed loop: how spread the samples are over it (how many 32-byte blocks hold
one, and the share of the busiest one and ten), since one hot spot would show as a few blocks
holding most of them. Interleaved, --repeats rounds; each side's fastest round is kept.

Needs Linux perf (Debian: linux-perf; a process of one's own is sampled at perf_event_paranoid <= 2,
and the cpu-clock event works where the machine exposes no hardware counters) and numba.

    python benchmarks/loop_profile.py [--arm two_link] [--controller afc] [--arms 1,16,256]
                                      [--arm-steps 1000000] [--repeats 3] [--json benchmarks/loop_profile.json]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import os
import platform
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from throughput import batch_scenarios, share_start

from afc_mujoco.arms.arm import DEFAULT_ARM, SHIPPED_ARMS, Arm, load_arm
from afc_mujoco.kernel.law import HAVE_NUMBA
from afc_mujoco.kernel.mujoco_c import timers_off
from afc_mujoco.sim.simulation import BatchRun

FREQUENCY_HZ = 4000  # perf's samples per second of CPU time
BLOCK_BYTES = 32  # the grain of the spread of samples over the loop's machine code
NUMBA_CODE = "numba's machine code"
LOOP, SHARE = "closed loop", "MuJoCo's share"
MUJOCO = "libmujoco"
SHARED_FILES = {MUJOCO, "libm", "libc", "[kernel.kallsyms]", "ld-linux-x86-64"}  # MuJoCo's, and what it calls


def _file_of(dso: str) -> str:
    """A sample's file as a short name: the library's, or NUMBA_CODE for memory with no file."""
    name = Path(dso.strip("()")).name
    if name.startswith("perf-") and name.endswith(".map"):
        return NUMBA_CODE
    return name.split(".cpython")[0].split(".so")[0]  # _helperlib.cpython-311-x86_64-linux-gnu.so: _helperlib


def sampled(call: Callable[[], object], data: Path) -> tuple[float, list[tuple[int, str]]]:
    """Wall seconds of call() and perf's samples of it: (instruction address, file) each."""
    perf = subprocess.Popen(["perf", "record", "-q", "-e", "cpu-clock", "-F", str(FREQUENCY_HZ), "-o", str(data),
                             "-p", str(os.getpid())], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(0.5)  # perf attaches; this process sleeps meanwhile, which cpu-clock does not sample
    start = time.perf_counter()
    call()
    wall = time.perf_counter() - start
    perf.send_signal(signal.SIGINT)
    _, error = perf.communicate()
    if perf.returncode not in (0, -signal.SIGINT) or not data.exists():  # perf ends by re-raising the SIGINT
        raise SystemExit(f"loop_profile: perf record failed (exit {perf.returncode}): {error.decode().strip()[-200:]}")
    script = subprocess.run(["perf", "script", "-i", str(data), "-F", "ip,dso"], capture_output=True, text=True,
                            check=True).stdout
    samples = [(int(ip, 16), _file_of(dso)) for ip, dso in (line.split(maxsplit=1) for line in script.splitlines()
                                                           if line.strip())]
    return wall, samples


def by_file(samples: list[tuple[int, str]]) -> dict[str, float]:
    """Each file's fraction of the samples, largest first."""
    counts = collections.Counter(file for _, file in samples)
    return {file: count / len(samples) for file, count in counts.most_common()}


def loop_only(loop: dict[str, float], share: dict[str, float]) -> dict[str, float]:
    """Per file of the loop's own code, its fraction of the loop's samples less its fraction of the share's."""
    own = {file for file in (*loop, *share) if file not in SHARED_FILES}
    return dict(sorted(((file, loop.get(file, 0.0) - share.get(file, 0.0)) for file in own), key=lambda f: -f[1]))


def spread(samples: list[tuple[int, str]]) -> dict[str, float]:
    """How numba's machine code samples spread over BLOCK_BYTES blocks: how many hold one, the busiest's share."""
    blocks = collections.Counter(ip // BLOCK_BYTES for ip, file in samples if file == NUMBA_CODE)
    total = sum(blocks.values())
    busiest = [count for _, count in blocks.most_common(10)]
    return {"samples": total, "blocks_with_a_sample": len(blocks),
            "busiest_block_share": busiest[0] / total if total else 0.0,
            "ten_busiest_blocks_share": sum(busiest) / total if total else 0.0}


def profile(arm: Arm, controller: str, arms: int, steps: int, repeats: int, folder: Path) -> dict[str, object]:
    """One batch's closed loop and MuJoCo's share, sampled in turn repeats times; the fastest round of each."""
    from compiled_ceilings import mujoco_share

    arm_steps = arms * steps
    BatchRun(batch_scenarios(arms, 10, arm, controller), engine="compiled").run()  # load (or compile) the loop
    rounds: dict[str, list[tuple[float, list[tuple[int, str]]]]] = {LOOP: [], SHARE: []}
    for r in range(repeats):
        run = BatchRun(batch_scenarios(arms, steps, arm, controller), engine="compiled")
        rounds[LOOP].append(sampled(run.run, folder / f"loop{r}.data"))
        assert run.engine_used == "compiled"
        model, data, arguments = share_start(run, controller)
        with timers_off():
            mujoco_share(*arguments, 2)
            rounds[SHARE].append(sampled(functools.partial(mujoco_share, *arguments, steps), folder / f"share{r}.data"))
        del model, data
    best = {side: min(samples, key=lambda s: s[0]) for side, samples in rounds.items()}
    files = {side: by_file(samples) for side, (_, samples) in best.items()}
    beyond = loop_only(files[LOOP], files[SHARE])
    ns = {side: 1e9 * wall / arm_steps for side, (wall, _) in best.items()}
    spread_of = spread(best[LOOP][1])
    print(f"{controller} on {arm.name}, {arms} arms x {steps} steps: closed loop {ns[LOOP]:.0f} ns per arm-step, "
          f"MuJoCo's share {ns[SHARE]:.0f} (fastest of {repeats}); the loop's own code:")
    for file, fraction in beyond.items():
        if fraction >= 0.001:
            print(f"  {file:28s} {100 * fraction:5.1f} % of its samples, {fraction * ns[LOOP]:6.1f} ns per arm-step")
    both = ", ".join(f"{file} {100 * files[LOOP][file]:.1f} / {100 * files[SHARE].get(file, 0.0):.1f} %"
                     for file in files[LOOP] if file in SHARED_FILES - {MUJOCO})
    print(f"  in all {100 * sum(beyond.values()):.1f} %; MuJoCo's libraries (loop / share): {both}")
    print(f"  numba's code of the loop: {spread_of['samples']:.0f} samples "
          f"over {spread_of['blocks_with_a_sample']:.0f} blocks of {BLOCK_BYTES} bytes, the busiest holding "
          f"{100 * spread_of['busiest_block_share']:.1f} %, the ten busiest {100 * spread_of['ten_busiest_blocks_share']:.1f} %",
          flush=True)
    return {
        "arms": arms, "steps": steps,
        "ns_per_arm_step": ns,
        "fraction_of_samples": files,
        "loop_only_fraction_of_loop": beyond,
        "loop_only_ns_per_arm_step": {file: fraction * ns[LOOP] for file, fraction in beyond.items()},
        "loop_only_total_fraction": sum(beyond.values()),
        "numba_code_spread": spread_of,
        "samples": {side: len(samples) for side, (_, samples) in best.items()},
        "all_wall_s": {side: [wall for wall, _ in samples] for side, samples in rounds.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arm", default=DEFAULT_ARM, choices=SHIPPED_ARMS)
    parser.add_argument("--controller", default="afc", choices=("afc", "pd"))
    parser.add_argument("--arms", default="1,16,256", help="batch sizes, comma-separated")
    parser.add_argument("--arm-steps", type=int, default=1_000_000, help="per batch: steps = this / arms")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    if shutil.which("perf") is None:
        raise SystemExit("loop_profile: needs Linux perf on the PATH (Debian: apt-get install linux-perf)")
    if not HAVE_NUMBA:
        raise SystemExit("loop_profile: needs numba (pip install \".[fast]\"): it profiles the compiled loop")
    load = list(os.getloadavg())
    arm = load_arm(args.arm)
    with tempfile.TemporaryDirectory() as folder:
        rows = [profile(arm, args.controller, n, args.arm_steps // n, args.repeats, Path(folder))
                for n in (int(size) for size in args.arms.split(","))]
    result = {
        "what": "the compiled closed loop's perf samples by the file of the sampled instruction, against MuJoCo's "
                "share of the same batch: what of the loop is beyond MuJoCo",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "load_average_at_start": load,
        "arm": args.arm, "controller": args.controller, "repeats": args.repeats, "sampling_hz": FREQUENCY_HZ,
        "batches": rows,
    }
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
