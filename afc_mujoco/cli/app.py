"""The `afc-mujoco` command line. It only parses options and calls the package's functions."""

from __future__ import annotations

import subprocess
import sys
import time
from enum import Enum
from pathlib import Path
from typing import Annotated

import mujoco
import typer
from rich.console import Console
from rich.table import Table

from afc_mujoco import __version__
from afc_mujoco.paper.bench import RunReport, bench_scenarios, run_scenarios, table_rows, write_results
from afc_mujoco.controllers.base import AFCGains, PDGains
from afc_mujoco.disturbances.base import ConstantTorque, Disturbance, HarmonicForce, Spring
from afc_mujoco.recording.figures import ReportError, write_report
from afc_mujoco.recording.recording import RECORDING_FILE, StreamedRecording, ViewerError, viewer_command
from afc_mujoco.results import OutputError, prepare_output_dir
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario, ScenarioError, SimulationSettings
from afc_mujoco.sim.simulation import simulate
from afc_mujoco.sweep.executors import ClusterError
from afc_mujoco.sweep.spec import SweepError
from afc_mujoco.sweep.cli import sweep as sweep_command

app = typer.Typer(
    help="Active Force Control vs PD on the Mailah-Hewit-Meeran two-link arm, simulated in MuJoCo.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts hold units in square brackets, not markup
)
console = Console(width=110) if not sys.stdout.isatty() else Console()


def _print_version(value: bool) -> None:
    if value:
        print(f"afc-mujoco {__version__} (mujoco {mujoco.__version__})")
        raise typer.Exit()


@app.callback()
def _main_options(
    version: Annotated[bool, typer.Option(
        "--version", callback=_print_version, is_eager=True, help="Print the version and exit.")] = False,
) -> None:
    """Active Force Control vs PD on the Mailah-Hewit-Meeran two-link arm, simulated in MuJoCo."""

Integrator = Enum("Integrator", {name: name for name in INTEGRATORS}, type=str)  # type: ignore[misc]


class ControllerName(str, Enum):
    afc = "afc"
    pd = "pd"


class DisturbanceName(str, Enum):
    torque = "torque"
    spring = "spring"
    harmonic = "harmonic"


_AFC, _PD, _SIM = AFCGains(), PDGains(), SimulationSettings()
COption = Annotated[float, typer.Option("--c", help="AFC inertia-estimate factor: IN = c·diag(H) [-].")]
KcOption = Annotated[float, typer.Option("--kc", help="AFC constant Kc [-] (1 = full AFC).")]
TimestepOption = Annotated[float, typer.Option("--timestep", help="Simulation and control step [s].")]
IntegratorOption = Annotated[Integrator, typer.Option("--integrator", help="MuJoCo integrator.")]
DurationOption = Annotated[float, typer.Option("--duration", help="Simulated time [s].")]
FeedforwardOption = Annotated[bool, typer.Option(
    "--feedforward/--no-feedforward", help="AFC: add the path's joint acceleration to θ̈ref.")]
OutOption = Annotated[Path, typer.Option(
    "--out", help="Folder for results.json, timings.json and recording.rrd.")]
RecordOption = Annotated[bool, typer.Option(
    "--record/--no-record", help="Write the rerun recording recording.rrd into --out.")]
CheckOption = Annotated[bool, typer.Option(
    "--check", help="Exit 1 unless the paper's qualitative claims hold.")]


def _settings(timestep: float, integrator: Integrator, duration: float) -> SimulationSettings:
    return SimulationSettings(timestep_s=timestep, integrator=integrator.value, duration_s=duration)


def _simulate_and_write(scenarios: list[Scenario], out: Path, command: str, *, record: bool,
                        claims: bool) -> RunReport:
    """Simulate and write results.json; with record, also recording.rrd, written by a second process
    while the batch runs. results.json is written only once the recording is complete."""
    if not record:
        report = run_scenarios(scenarios)
        write_results(report, out, claims=claims)
        return report
    with StreamedRecording(out / RECORDING_FILE, scenarios, command=command, keep_process=False) as recording:
        start = time.perf_counter()
        results = simulate(scenarios, on_block=recording.add)
        report = RunReport(results=results, wall_time_s=time.perf_counter() - start)
        finishing = time.perf_counter()
        path = recording.finish(results)
        waited = time.perf_counter() - finishing
        write_results(report, out, claims=claims)  # while the recording process exits
    console.print(f"wrote {path} ({waited:.2f} s after the simulation); open it with `afc-mujoco view {out}`")
    return report


def _print_report(report: RunReport, *, claims: bool) -> bool:
    """Print the table (and the claims); True when every claim holds."""
    rows = table_rows(report)
    table = Table(title="Track error, MuJoCo vs the paper's Table 1")
    for column in rows[0]:
        left = column in ("controller", "disturbance", "verdict")
        table.add_column(column, justify="left" if left else "right", no_wrap=True)
    for row in rows:
        table.add_row(*row.values())
    console.print(table)
    if not claims:
        return True
    verdicts = report.claims()
    for claim in verdicts:
        console.print(f"{'PASS' if claim.holds else 'FAIL'}  {claim.text}")
    return all(c.holds for c in verdicts)


@app.command()
def bench(
    c: COption = _AFC.c,
    kc: KcOption = _AFC.kc,
    timestep: TimestepOption = _SIM.timestep_s,
    integrator: IntegratorOption = Integrator(_SIM.integrator),  # type: ignore[call-arg]
    duration: DurationOption = _SIM.duration_s,
    feedforward: FeedforwardOption = _AFC.feedforward,
    out: OutOption = Path("results"),
    check: CheckOption = False,
    record: RecordOption = True,
) -> None:
    """Run the paper's eight cases (AFC and PD under each disturbance) as one batch."""
    settings = _settings(timestep, integrator, duration)
    afc = AFCGains(c=c, kc=kc, feedforward=feedforward)
    scenarios = bench_scenarios(afc, PDGains(), settings)
    out = prepare_output_dir(out)
    report = _simulate_and_write(scenarios, out, "bench", record=record, claims=True)
    holds = _print_report(report, claims=True)
    console.print(f"wrote {out / 'results.json'} ({report.wall_time_s:.2f} s wall)")
    if check and not holds:
        raise typer.Exit(code=1)


@app.command()
def run(
    ctx: typer.Context,
    controller: Annotated[ControllerName, typer.Option("--controller", help="afc or pd.")] = ControllerName.afc,
    disturbance: Annotated[list[DisturbanceName] | None, typer.Option(
        "--disturbance", help="A disturbance to apply; repeat for several.")] = None,
    kp: Annotated[float | None, typer.Option(
        "--kp", help="Position gain: AFC [s^-2] (default 750), PD [N m/rad] (default 700).")] = None,
    kd: Annotated[float | None, typer.Option(
        "--kd", help="Velocity gain: AFC [s^-1] (default 500), PD [N m s/rad] (default 2.5).")] = None,
    c: COption = _AFC.c,
    kc: KcOption = _AFC.kc,
    torque: Annotated[tuple[float, float], typer.Option(
        "--torque-nm", help="Constant disturbance torque on (shoulder, elbow) [N m].")] = (10.0, 10.0),
    amplitude: Annotated[float, typer.Option("--harmonic-amplitude", help="Harmonic force amplitude [N].")] = 15.0,
    frequency: Annotated[float, typer.Option(
        "--harmonic-frequency", help="Harmonic force frequency [rad/s].")] = 5.0,
    stiffness: Annotated[float, typer.Option("--spring-stiffness", help="Spring stiffness [N/m].")] = 250.0,
    anchor: Annotated[tuple[float, float], typer.Option(
        "--spring-anchor", help="Spring's fixed point (x, y) [m].")] = (0.25, 0.1),
    timestep: TimestepOption = _SIM.timestep_s,
    integrator: IntegratorOption = Integrator(_SIM.integrator),  # type: ignore[call-arg]
    duration: DurationOption = _SIM.duration_s,
    feedforward: FeedforwardOption = _AFC.feedforward,
    out: OutOption = Path("results"),
    record: RecordOption = True,
) -> None:
    """Run one scenario: a controller under any combination of disturbances."""
    chosen = {d.value for d in disturbance or []}
    _refuse_options_that_do_not_apply(ctx, controller.value, chosen)
    settings = _settings(timestep, integrator, duration)
    gains: AFCGains | PDGains
    if controller is ControllerName.afc:
        gains = AFCGains(kp=_AFC.kp if kp is None else kp, kd=_AFC.kd if kd is None else kd,
                         c=c, kc=kc, feedforward=feedforward)
    else:
        gains = PDGains(kp=_PD.kp if kp is None else kp, kd=_PD.kd if kd is None else kd)
    disturbances: list[Disturbance] = []
    if "torque" in chosen:
        disturbances.append(ConstantTorque(torque_nm=torque))
    if "harmonic" in chosen:
        disturbances.append(HarmonicForce(amplitude_n=amplitude, frequency_rad_s=frequency))
    if "spring" in chosen:
        disturbances.append(Spring(stiffness_n_per_m=stiffness, anchor_m=anchor))
    scenario = Scenario(controller=gains, disturbances=tuple(disturbances), simulation=settings)
    out = prepare_output_dir(out)
    report = _simulate_and_write([scenario], out, "run", record=record, claims=False)
    _print_report(report, claims=False)
    console.print(f"wrote {out / 'results.json'} ({report.wall_time_s:.2f} s wall)")


# Options of `run` that only mean something for one controller or one disturbance kind.
_OPTION_APPLIES_TO = {
    "c": ("--c", "afc"), "kc": ("--kc", "afc"), "feedforward": ("--feedforward/--no-feedforward", "afc"),
    "torque": ("--torque-nm", "torque"), "amplitude": ("--harmonic-amplitude", "harmonic"),
    "frequency": ("--harmonic-frequency", "harmonic"), "stiffness": ("--spring-stiffness", "spring"),
    "anchor": ("--spring-anchor", "spring"),
}


def _refuse_options_that_do_not_apply(ctx: typer.Context, controller: str, disturbances: set[str]) -> None:
    """A value given for a controller or disturbance the run does not use is a mistake, not a no-op."""
    for name, (flag, applies_to) in _OPTION_APPLIES_TO.items():
        if ctx.get_parameter_source(name).name != "COMMANDLINE":
            continue
        if applies_to == "afc" and controller != "afc":
            raise ScenarioError(f"{flag} applies to AFC only, not to --controller {controller}")
        if applies_to not in ("afc", *disturbances):
            raise ScenarioError(f"{flag} applies to the {applies_to} disturbance: add --disturbance {applies_to}")


@app.command()
def view(
    path: Annotated[Path, typer.Argument(help="A .rrd recording, or a folder holding recording.rrd.")] = Path("results"),
) -> None:
    """Open a recording in rerun's viewer (the `rerun` command); never in CI or without a display."""
    command = viewer_command(path)
    console.print(f"opening {command[1]} in {command[0]}")
    raise typer.Exit(code=subprocess.call(command))


@app.command("report")
def report_command(
    results: Annotated[Path, typer.Argument(help="Folder of a run: results.json and recording.rrd.")] = Path("results"),
    to: Annotated[Path | None, typer.Option(
        "--to", help="Folder for the PNG figures and table.md [default: RESULTS/figures].")] = None,
) -> None:
    """Draw the paper's figures (path and track error per disturbance, AFC vs PD) and table.md."""
    for path in write_report(results, results / "figures" if to is None else to):
        console.print(f"wrote {path}")


app.command("sweep")(sweep_command)


def main() -> None:
    """Console entry point: bad input is one line on stderr and exit code 2, never a traceback."""
    try:
        code = app(standalone_mode=False)
    except (ScenarioError, OutputError, ReportError, ViewerError, SweepError, ClusterError) as error:
        print(f"afc-mujoco: error: {error}", file=sys.stderr)
        sys.exit(2)
    except typer.Abort:
        print("afc-mujoco: aborted", file=sys.stderr)
        sys.exit(130)
    except typer.TyperException as error:  # click's usage errors: bad option names and values
        message = error.format_message() if hasattr(error, "format_message") else str(error)
        if type(error).__name__ == "NoArgsIsHelpError":  # bare `afc-mujoco`: the message is the help
            print(message)
        else:
            print(f"afc-mujoco: error: {message}", file=sys.stderr)
        sys.exit(getattr(error, "exit_code", 2))
    sys.exit(code if isinstance(code, int) else 0)
