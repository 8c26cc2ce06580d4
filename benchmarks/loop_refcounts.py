"""Where the compiled loop's fixed cost per step goes: numba's reference counts, counted per step.

Inside numba-compiled code an array handed to a function that is not inlined, a view taken or an array
a ufunc with an `out` argument returns may have its reference count raised and lowered (`NRT_incref`,
`NRT_decref`: a call and one atomic instruction each), where numba's pruning pass does not cancel the
pair. This script counts those calls per step of a batch, by the compiled function that makes them
(every law is inlined, kernel/law.py, and the loop's arrays are borrowed from its caller,
kernel/borrow.py: what remains would be the generated loop's own, for arrays it allocates): gdb stops at
both functions in a process that runs the batch on the compiled engine and notes each caller. The count
of a run of --steps steps less that of a run of --base steps, over the difference, is the count per step
(what a run costs once drops out).

    python benchmarks/loop_refcounts.py [--controllers afc,pd] [--arms 1] [--steps 60] [--base 20]
        [--json benchmarks/loop_refcounts.json]

Needs gdb (not a dependency: `apt install gdb`) and the `fast` extra; slow, as gdb stops at every
call (a few tens of thousands). The counts are exact and do not depend on the machine's load.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CALLER = re.compile(r"<(_ZN[^+>]*)\+\d+>")  # a return address inside a compiled (mangled) function
GDB_SCRIPT = """set pagination off
set logging file {log}
set logging overwrite on
set logging redirect on
set logging enabled on
break NRT_incref
commands
silent
x/a $sp
c
end
break NRT_decref
commands
silent
x/a $sp
c
end
shell touch {go}
c
"""


def child(controller: str, arms: int, steps: int, go: Path, ready: Path) -> None:
    """Build the batch, load its compiled loop (a short run), say so, wait for `go`, then run it."""
    sys.path.insert(0, str(Path(__file__).parent))
    from throughput import batch_scenarios

    from afc_mujoco.arms.arm import DEFAULT_ARM, load_arm
    from afc_mujoco.sim.simulation import BatchRun

    arm = load_arm(DEFAULT_ARM)
    BatchRun(batch_scenarios(arms, 10, arm, controller), engine="compiled").run()
    run = BatchRun(batch_scenarios(arms, steps, arm, controller), engine="compiled")
    ready.write_text("ready")
    while not go.exists():
        time.sleep(0.02)
    run.run()


def caller_name(mangled: str) -> str:
    """The dotted name in a numba symbol (`_ZN<len><part>...` up to its type suffix)."""
    rest, parts = mangled[3:], []
    while rest[:1].isdigit():
        length = re.match(r"\d+", rest).group(0)  # type: ignore[union-attr]
        rest = rest[len(length):]
        parts.append(rest[:int(length)])
        rest = rest[int(length):]
    name = ".".join(parts)
    return re.sub(r"^afc_mujoco_loop_[0-9a-f]+", "<generated loop>", name)


def count(controller: str, arms: int, steps: int) -> collections.Counter[str]:
    """NRT_incref + NRT_decref calls of one run, by calling function."""
    with tempfile.TemporaryDirectory() as folder:
        go, ready, log = Path(folder, "go"), Path(folder, "ready"), Path(folder, "gdb.log")
        process = subprocess.Popen([sys.executable, __file__, "--child", "--controller", controller,
                                    "--arms", str(arms), "--steps", str(steps), "--flags", folder])
        while not ready.exists():
            if process.poll() is not None:
                raise SystemExit(f"the batch process ended with code {process.returncode}")
            time.sleep(0.05)
        script = Path(folder, "count.gdb")
        script.write_text(GDB_SCRIPT.format(log=log, go=go))
        subprocess.run(["gdb", "-p", str(process.pid), "-batch", "-x", str(script)],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        process.wait()
        counts: collections.Counter[str] = collections.Counter()
        for line in log.read_text().splitlines():
            if match := CALLER.search(line):
                counts[caller_name(match.group(1))] += 1
        return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", default="afc,pd", help="comma-separated (child: one)")
    parser.add_argument("--arms", type=int, default=1)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--base", type=int, default=20)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--flags", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.controllers, args.arms, args.steps, args.flags / "go", args.flags / "ready")
        return
    if shutil.which("gdb") is None:
        raise SystemExit("loop_refcounts.py needs gdb (apt install gdb)")
    if args.steps <= args.base:
        raise SystemExit("--steps must be more than --base")
    results = []
    for controller in args.controllers.split(","):
        long, short = count(controller, args.arms, args.steps), count(controller, args.arms, args.base)
        per_step = {name: (long[name] - short[name]) / (args.steps - args.base) for name in long}
        per_step = {name: n for name, n in sorted(per_step.items(), key=lambda item: -item[1]) if n > 0}
        total = sum(per_step.values())
        print(f"{controller}, {args.arms} arm(s): {total:.1f} NRT_incref + NRT_decref calls per step")
        for name, n in per_step.items():
            print(f"  {n:7.1f}  {name}")
        results.append({"controller": controller, "per_step_total": total, "per_step": per_step})
    if args.json:
        args.json.write_text(json.dumps({"what": __doc__.splitlines()[0], "arms": args.arms, "steps": args.steps,
                                         "base": args.base, "runs": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
