"""The `afc-mujoco sweep` command: parses options and calls `sweep_run.run_sweep`."""

from __future__ import annotations

import os
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from afc_mujoco.cli.paths import folder
from afc_mujoco.limits import local_workers
from afc_mujoco.results import arm_steps_per_s
from afc_mujoco.sweep.executors import DEFAULT_BATCH_SIZE, DaskExecutor, LocalExecutor
from afc_mujoco.sweep.parameters import SweepError, parameter_table
from afc_mujoco.sweep.progress import PlainProgress, RichProgress, SweepProgress, rate_text
from afc_mujoco.sweep.run import run_sweep
from afc_mujoco.sweep.spec import build_spec


class ExecutorName(StrEnum):
    local = "local"
    dask = "dask"


_WORKERS = os.cpu_count() or 1


def sweep(
    spec_file: Annotated[Path | None, typer.Argument(
        help="TOML sweep file: a grid table (or several) of parameters, an optional figures table.",
        show_default=False)] = None,
    param: Annotated[list[str] | None, typer.Option(
        "--param", "-p", help="NAME=VALUES, repeatable: a value, a list a,b,c, or a range start:stop:count "
        "(start:stop:count:log for geometric). Crossed into a grid; see --list-parameters.")] = None,
    arm: Annotated[str | None, typer.Option(
        "--arm", help="The arm(s), comma-separated: two_link, three_link, puma560 or MJCF files; the same as "
        "-p arm=ARMS.", show_default=False)] = None,
    out: Annotated[Path, typer.Option("--out", parser=folder, metavar="<path>", help="Folder for plan.json, batches/, results.csv/.json, "
                                       "timings.json and figures/.")] = Path("results/sweep"),
    workers: Annotated[int | None, typer.Option(
        "--workers", min=1, help=f"Worker processes (local) or workers of the local Dask cluster, at most one per "
        f"core [default: {_WORKERS}, one per core]; with --scheduler, how finely to cut the sweep [default: the "
        "cluster's threads].", show_default=False)] = None,
    batch_size: Annotated[int | None, typer.Option(
        "--batch-size", min=1, help=f"At most this many scenarios per MuJoCo model (a new sweep's; default "
        f"{DEFAULT_BATCH_SIZE}).", show_default=False)] = None,
    executor: Annotated[ExecutorName | None, typer.Option(
        "--executor", help="local: a process pool on this machine; dask: Dask distributed tasks "
        "(extra 'cluster'). Default: local, or dask with --scheduler.", show_default=False)] = None,
    scheduler: Annotated[str | None, typer.Option(
        "--scheduler", help="Address of a running Dask scheduler (implies --executor dask); without it "
        "dask starts a local cluster.", show_default=False)] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Finish the interrupted sweep in --out: run only "
                                          "its missing batches.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace a sweep already in --out.")] = False,
    heatmap: Annotated[list[str] | None, typer.Option(
        "--heatmap", help="X,Y: heat map of mean track error over two swept parameters (repeatable).")] = None,
    line: Annotated[list[str] | None, typer.Option(
        "--line", help="X: line plot of mean track error over one swept parameter (repeatable).")] = None,
    figures: Annotated[bool, typer.Option("--figures/--no-figures", help="Draw figures (extra 'plot').")] = True,
    list_parameters: Annotated[bool, typer.Option(
        "--list-parameters", help="Print the parameters a sweep can vary, and exit.")] = False,
) -> None:
    """Run a grid of scenarios in batches on all cores (or a Dask cluster); write results and figures."""
    console = Console(width=110) if not sys.stdout.isatty() else Console()
    if list_parameters:
        if spec_file is not None or param or arm is not None or resume or heatmap or line:
            raise SweepError("--list-parameters prints the parameters and runs no sweep: give it without a sweep "
                             "file, -p, --arm, --resume, --heatmap or --line")
        _print_parameters(console)
        return
    param = [*(param or []), *([] if arm is None else [f"arm={arm}"])]
    given = spec_file is not None or bool(param)
    if resume and batch_size is not None:
        raise SweepError("--batch-size cuts a new sweep into batches: a resumed sweep keeps its plan's (drop it)")
    if scheduler is not None and executor is ExecutorName.local:
        raise SweepError("--scheduler is the address of a Dask scheduler: it goes with --executor dask, not local")
    if not given and not resume:
        raise SweepError("nothing to sweep: give a TOML file and/or -p NAME=VALUES (see --list-parameters)")
    spec = build_spec(spec_file, param or (), heatmaps=heatmap or (), lines=line or ()) \
        if given or not resume else None
    wanted = build_spec(heatmaps=heatmap or (), lines=line or ()).figures if (heatmap or line) else None
    if scheduler is None:  # this machine's processes: no more than its cores
        workers, note = local_workers(workers if workers is not None else _WORKERS)
        if note:
            print(f"afc-mujoco: {note}", file=sys.stderr)
    runner = DaskExecutor(scheduler, workers) if executor is ExecutorName.dask or scheduler else LocalExecutor(workers)
    progress: SweepProgress = RichProgress() if sys.stderr.isatty() else PlainProgress(sys.stderr)
    outcome = run_sweep(spec, out, executor=runner, batch_size=batch_size or DEFAULT_BATCH_SIZE, resume=resume,
                        overwrite=overwrite,
                        progress=progress, draw=figures, figures=spec.figures if spec else wanted)
    unstable = outcome.scenarios_done - outcome.scenarios_stable
    say = lambda text: console.print(text, soft_wrap=True, highlight=False, markup=False)  # noqa: E731
    total = outcome.scenarios_total
    counts = f"{total} scenario{'s' if total != 1 else ''}, {outcome.scenarios_stable} stable, {unstable} unstable"
    if outcome.already_complete:
        say(f"'{outcome.out}' holds a complete sweep ({counts}): nothing to run, its results and timings kept")
    else:
        say(f"wrote {outcome.out / 'results.csv'} and results.json: {counts}")
    for path in outcome.figures:
        say(f"wrote {path}")
    for note in outcome.figure_notes:
        say(note)
    if outcome.already_complete:
        return
    compile_s = outcome.compile_s or 0.0
    rate = rate_text(arm_steps_per_s(outcome.arm_steps_run, outcome.wall_time_s, compile_s) or 0.0)
    plural = "s" if runner.workers != 1 else ""
    compiling = f", about {compile_s:.1f} s of it compiling the loop, once" if compile_s > 0 else ""
    say(f"ran {outcome.batches_run} of {outcome.batches_total} batches in {outcome.wall_time_s:.1f} s wall{compiling} "
        f"({rate}{' without it' if compiling else ''}, {runner.name} executor, "
        f"{runner.workers} worker{plural})")


def _print_parameters(console: Console) -> None:
    table = Table(title=escape("Sweep parameters (-p NAME=VALUES, or keys of a TOML [grid])"))
    for column in ("name", "default", "applies to", "meaning"):
        table.add_column(column, overflow="fold", no_wrap=column == "name")  # a name is copied whole
    for row in parameter_table():
        table.add_row(*(escape(v) for v in row.values()))  # units such as [s] are not markup
    console.print(table)

