"""The `afc-mujoco` command line. It only parses options and calls the package's functions."""

from __future__ import annotations

import os
import shlex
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
from afc_mujoco.arms.arm import default_arm
from afc_mujoco.arms.path import CirclePath
from afc_mujoco.cli.paths import folder
from afc_mujoco.controllers.afc import AFCController, AFCGains
from afc_mujoco.errors import AfcMujocoError, Interrupted
from afc_mujoco.kernel.law import ENGINE_VARIABLE, ENGINES, EngineError
from afc_mujoco.kernel.law import engine as choose_engine
from afc_mujoco.limits import check_run
from afc_mujoco.mujoco_warnings import silence_mujoco_warnings
from afc_mujoco.outputs import OutputFolder
from afc_mujoco.paper.bench import (
    RunReport,
    field_scenarios,
    paper_record,
    run_scenarios,
    table_rows,
    timed,
    write_results,
)
from afc_mujoco.paper.table import DISTURBANCE_CASES
from afc_mujoco.recording import RECORDING_FILE, StreamedRecording, viewer_command
from afc_mujoco.recording.figures import write_report
from afc_mujoco.sensors.settings import PRESETS, ActuatorSettings, SensorSettings
from afc_mujoco.sim.analysis import CRITICAL_C_SEARCHED, LoopSensors, coupling_eigenvalues, critical_c, path_inertia
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate
from afc_mujoco.sweep.cli import sweep as sweep_command
from afc_mujoco.sweep.parameters import ALIASES, SweepError, format_value
from afc_mujoco.sweep.spec import parse_param_option
from afc_mujoco.user_parts import part_failure

app = typer.Typer(
    help="Active Force Control and its baselines on the Mailah-Hewit-Meeran two-link arm (or any MJCF arm), "
    "simulated in MuJoCo.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts hold units in square brackets, not markup
)
console = Console(width=150) if not sys.stdout.isatty() else Console()


def _print_version(value: bool) -> None:
    if value:
        print(f"afc-mujoco {__version__} (mujoco {mujoco.__version__})")
        raise typer.Exit()


@app.callback()
def _main_options(
    version: Annotated[bool, typer.Option(
        "--version", callback=_print_version, is_eager=True, help="Print the version and exit.")] = False,
    engine: Annotated[str | None, typer.Option(
        "--engine", help="the simulation loop: auto (compiled where numba is installed and every part has a "
                         "compiled form), compiled, or numpy; the same numbers either way "
                         f"[default: ${ENGINE_VARIABLE}, else auto]")] = None,
) -> None:
    """Active Force Control vs PD on the Mailah-Hewit-Meeran two-link arm, simulated in MuJoCo."""
    if engine is not None and (engine.strip().lower() or "auto") not in ENGINES:  # named as the option it is
        raise EngineError(f"--engine {engine!r} is not one of {', '.join(ENGINES)}")
    chosen = choose_engine(engine)  # a bad name or a missing numba: one line, before any work
    os.environ[ENGINE_VARIABLE] = chosen  # read by every batch, in this process and in sweep workers

Integrator = Enum("Integrator", {name: name for name in INTEGRATORS}, type=str)  # type: ignore[misc]

_SIM = SimulationSettings()
# Default None, so that -p timestep_s=... (a sweep's name) works too; given both ways, one line (`_settings_params`)
TimestepOption = Annotated[float | None, typer.Option(
    "--timestep", help=f"Simulation and control step [s]; the same as -p timestep_s=... [default: {_SIM.timestep_s}]",
    show_default=False)]
IntegratorOption = Annotated[Integrator | None, typer.Option(
    "--integrator", help=f"MuJoCo integrator; the same as -p integrator=... [default: {_SIM.integrator}]",
    show_default=False)]
DurationOption = Annotated[float | None, typer.Option(
    "--duration", help=f"Simulated time [s]; the same as -p duration_s=... [default: {_SIM.duration_s}]",
    show_default=False)]
ParamOption = Annotated[list[str] | None, typer.Option(
    "--param", "-p", help="NAME=VALUE, repeatable: a parameter of a controller or disturbance, e.g. afc.c=0.9, "
    "pd.kd=5, torque.torque_nm=5;2 (names: afc-mujoco sweep --list-parameters).", show_default=False)]
OutOption = Annotated[Path, typer.Option(
    "--out", parser=folder, metavar="<path>", help="Folder for results.json, timings.json and recording.rrd.")]
RecordOption = Annotated[bool, typer.Option(
    "--record/--no-record", help="Write the rerun recording recording.rrd into --out.")]
CheckOption = Annotated[bool, typer.Option(
    "--check", help="Exit 1 unless every one of the paper's qualitative claims holds (one about a case that did "
    "not run is not judged, and fails the check).")]
OverwriteOption = Annotated[bool, typer.Option(
    "--overwrite", help="Replace the run already in --out (its results, recording, figures or sweep).")]


ArmOption = Annotated[str | None, typer.Option(
    "--arm", help="The arm: two_link (the paper's, default), three_link, puma560, or an MJCF file following the "
    "conventions (README, 'Bring your own arm'); the same as -p arm=ARM.", show_default=False)]
SensorsOption = Annotated[str | None, typer.Option(
    "--sensors", help=f"Sensor and drive preset: {', '.join(PRESETS)} [default: ideal] (settings in README, 'Does AFC "
    "survive real sensors?'); the same as -p sensors=PRESET; -p sensors.X=... / actuator.X=... replace single "
    "settings.", show_default=False)]


def _settings_params(params: list[str] | None, timestep: float | None, integrator: Integrator | None,
                     duration: float | None, sensors: str | None, arm: str | None) -> list[str]:
    """The -p options and, as -p options too, the settings given as options of their own (one line if a
    parameter is given both ways)."""
    options = {"timestep_s": ("--timestep", timestep), "integrator": ("--integrator", integrator and integrator.value),
               "duration_s": ("--duration", duration), "sensors": ("--sensors", sensors), "arm": ("--arm", arm)}
    given = [*(params or [])]
    for text in given:
        name = text.partition("=")[0].strip()
        option, value = options.get(ALIASES.get(name, name), ("", None))
        if value is not None:
            raise SweepError(f"{option} and -p {name}=... both set {ALIASES.get(name, name)}: give one")
    return [*given, *(f"{name}={value!r}" if isinstance(value, float) else f"{name}={value}"
                      for name, (_, value) in options.items() if value is not None)]


def _simulate_and_write(scenarios: list[Scenario], out: Path, command: str, *, record: bool,
                        claims: bool) -> RunReport:
    """Simulate and write results.json; with record, also recording.rrd, written by a second process
    while the batch runs. results.json is written only once the recording is complete."""
    if not record:
        report = run_scenarios(scenarios)
        write_results(report, out, claims=claims)
        return report
    with StreamedRecording(out / RECORDING_FILE, scenarios, command=command, keep_process=False) as recording:
        report = timed(lambda: simulate(scenarios, on_block=recording.add))
        finishing = time.perf_counter()
        path = recording.finish(report.results, paper_record)
        waited = time.perf_counter() - finishing
        write_results(report, out, claims=claims)  # while the recording process exits
    console.print(f"wrote {path} ({waited:.2f} s after the simulation); open it with `afc-mujoco view {shlex.quote(str(out))}`")
    return report


def _wall_text(report: RunReport) -> str:
    """'1.05 s wall', and what of it compiled the loop (once per set of parts)."""
    compiling = f", {report.compile_s:.1f} s of it compiling the loop, once" if report.compile_s > 0 else ""
    return f"{report.wall_time_s:.2f} s wall{compiling}"


def _print_report(report: RunReport, *, claims: bool) -> bool:
    """Print the table (and the claims); True when every claim holds."""
    rows = table_rows(report)
    arms = sorted({r.scenario.arm.name for r in report.results})
    compared = "paper (mm)" in rows[0]  # some case is one of Table 1's
    table = Table(title="Track error, MuJoCo vs the paper's Table 1" if compared
                  else f"Track error on the arm{'s' if len(arms) > 1 else ''} {', '.join(arms)}")
    for column in rows[0]:
        left = column in ("controller", "disturbance", "verdict")
        widest = max(len(row[column]) for row in rows)  # a value is never cut; on a narrow terminal headers wrap
        table.add_column(column, justify="left" if left else "right", min_width=widest, overflow="fold")
    for row in rows:
        table.add_row(*row.values())
    console.print(table)
    if not claims:
        return True
    verdicts = report.claims()
    for claim in verdicts:
        if claim.holds is None:
            console.print(f"NOT JUDGED  {claim.text}: a case it is about is not in this run", markup=False)
        else:
            console.print(f"{'PASS' if claim.holds else 'FAIL'}  {claim.text}", markup=False)
    return all(c.holds is True for c in verdicts)


@app.command()
def bench(
    controllers: Annotated[str, typer.Option(
        "--controllers", help="Controllers to compare, comma-separated: registered names (afc, pd, pid, ctc, "
        "tdc, dob, ...) or module:Class / file.py:Class.")] = "afc,pd",
    disturbances: Annotated[str, typer.Option(
        "--disturbances", help="Disturbance cases, comma-separated: none, a kind (torque, spring, harmonic, "
        "friction, payload, ...) or kinds joined by '+'.")] = ",".join(DISTURBANCE_CASES),
    param: ParamOption = None,
    arm: ArmOption = None,
    sensors: SensorsOption = None,
    timestep: TimestepOption = None,
    integrator: IntegratorOption = None,
    duration: DurationOption = None,
    out: OutOption = Path("results"),
    check: CheckOption = False,
    record: RecordOption = True,
    overwrite: OverwriteOption = False,
) -> None:
    """Run every controller under every disturbance case as one batch (default: the paper's eight cases).

    The paper's claims are judged (and --check applies) on the paper's arm only."""
    for text in param or []:  # its table tells cases apart by controller and disturbance only
        name, values = parse_param_option(text)
        if len(values) > 1:
            raise SweepError(f"bench takes one value per parameter, and -p {text.strip()} gives {len(values)}: "
                             "use sweep to vary it")
    scenarios = field_scenarios(controllers, disturbances,
                                _settings_params(param, timestep, integrator, duration, sensors, arm))
    check_run(scenarios, record=record, out=out)
    claims = all(s.arm == default_arm() for s in scenarios)
    with OutputFolder.open(out) as folder:
        folder.claim(replace=overwrite)
        report = _simulate_and_write(scenarios, out, "bench", record=record, claims=claims)
    holds = _print_report(report, claims=claims)
    if not claims:
        console.print("the paper's claims concern its two-link arm: not judged on this arm")
    console.print(f"wrote {out / 'results.json'} ({_wall_text(report)})")
    if check and not holds:
        raise typer.Exit(code=1)


@app.command()
def run(
    controller: Annotated[str, typer.Option(
        "--controller", help="A registered controller (afc, pd, pid, ctc, tdc, dob, ...) or module:Class / "
        "file.py:Class.")] = AFCController.name,
    disturbance: Annotated[list[str] | None, typer.Option(
        "--disturbance", help="A disturbance kind to apply (or none); repeat for several.",
        show_default=False)] = None,
    param: ParamOption = None,
    arm: ArmOption = None,
    sensors: SensorsOption = None,
    timestep: TimestepOption = None,
    integrator: IntegratorOption = None,
    duration: DurationOption = None,
    out: OutOption = Path("results"),
    record: RecordOption = True,
    overwrite: OverwriteOption = False,
) -> None:
    """Run one scenario: a controller under any combination of disturbances."""
    kinds = [d for d in disturbance or [] if d != "none"]
    case = "+".join(kinds) or "none"
    if len(disturbance or []) > len(kinds) and kinds:
        raise SweepError("--disturbance none cannot be combined with other disturbances")
    scenarios = field_scenarios(controller, case, _settings_params(param, timestep, integrator, duration, sensors, arm))
    if len(scenarios) != 1:
        raise SweepError(f"run takes one value per parameter, which gives {len(scenarios)} scenarios: use sweep")
    (scenario,) = scenarios
    check_run(scenarios, record=record, out=out)
    with OutputFolder.open(out) as folder:
        folder.claim(replace=overwrite)
        report = _simulate_and_write([scenario], out, "run", record=record, claims=False)
    _print_report(report, claims=False)
    console.print(f"wrote {out / 'results.json'} ({_wall_text(report)})")


@app.command()
def view(
    path: Annotated[Path, typer.Argument(help="A .rrd recording, or a folder holding recording.rrd.")] = Path("results"),
) -> None:
    """Open a recording in rerun's viewer (the `rerun` command); never in CI or without a display."""
    command = viewer_command(path)
    console.print(f"opening {command[-1]} in {command[0]}")
    raise typer.Exit(code=subprocess.call(command))


@app.command("report")
def report_command(
    results: Annotated[Path, typer.Argument(help="Folder of a run: results.json and recording.rrd.")] = Path("results"),
    to: Annotated[Path | None, typer.Option(
        "--to", parser=folder, metavar="<path>", help="Folder for the PNG figures and table.md [default: RESULTS/figures].")] = None,
) -> None:
    """Draw the paper's figures (path and track error per disturbance, every controller of the run) and table.md."""
    report = write_report(results, results / "figures" if to is None else to)
    for path in report.written:
        console.print(f"wrote {path}", markup=False, highlight=False)
    if report.figures_missing:
        console.print(f"no figures: {report.figures_missing}", markup=False, highlight=False)


app.command("sweep")(sweep_command)


# What the linearised loop (`sim.analysis`) models: the arm and its payload along its circle, AFC's gains, the
# control period and the linear parts of the measurement chain (`LoopSensors`); c is what it finds.
CRITICAL_C_PARAMETERS = (
    "arm", "payload_mass_kg", "timestep_s", "control_substeps", "afc.kp", "afc.kd", "afc.kc", "sensors",
    "sensors.delay_periods", "sensors.velocity", "sensors.acceleration", "sensors.acceleration_cutoff_hz",
    "sensors.acceleration_order", "sensors.torque_cutoff_hz", "sensors.torque_order", "sensors.matched_filter",
)


@app.command("critical-c")
def critical_c_command(
    arm: ArmOption = None,
    sensors: SensorsOption = None,
    param: Annotated[list[str] | None, typer.Option(
        "--param", "-p", help="NAME=VALUE, repeatable, one of what the linearised loop models: "
        f"{', '.join(CRITICAL_C_PARAMETERS)}; e.g. afc.kc=0.8, sensors.delay_periods=2.", show_default=False)] = None,
    timestep: TimestepOption = None,
    samples: Annotated[int, typer.Option("--samples", min=4, max=10_000,
                                         help="Poses along one revolution of the arm's circle.")] = 120,
) -> None:
    """Print AFC's stable range of c on an arm from the linearised loop (no disturbance; the delay and filters of
    the sensors if given): the critical c over poses of the circle and the one-step-delay bound."""
    for text in param or []:
        name = text.split("=", 1)[0].strip()
        if "=" in text and ALIASES.get(name, name) not in CRITICAL_C_PARAMETERS:
            raise SweepError(f"--param: '{name}' is not part of the linearised loop critical-c analyses (it models "
                             f"{', '.join(CRITICAL_C_PARAMETERS)}; c is what it finds)")
    (scenario,) = field_scenarios("afc", "none", _settings_params(param, timestep, None, None, sensors, arm))
    gains = scenario.controller
    assert isinstance(gains, AFCGains)
    try:
        loop_sensors = LoopSensors.of(scenario.sensors)
    except ValueError as error:
        raise SweepError(f"critical-c: {error}; choose another sensors preset or sensors.velocity/acceleration") from None
    inertias = path_inertia(scenario.path if isinstance(scenario.path, CirclePath) else None, arm=scenario.arm,
                            payload_mass_kg=scenario.payload_mass_kg, samples=samples)
    bound = float((2.0 / coupling_eigenvalues(inertias)[:, -1]).min())
    tolerance = 1e-3
    c_star = critical_c(inertias, gains, scenario.simulation.control_period_s, tolerance=tolerance,
                        sensors=None if loop_sensors == LoopSensors() else loop_sensors)
    chain = "" if loop_sensors == LoopSensors() else f" with the sensors' {_loop_sensors_text(loop_sensors)}"
    if c_star <= tolerance:  # unstable down to the bisection's resolution: no c worth the name
        stable = f"is stable for no c above {tolerance:g}"
    elif c_star >= CRITICAL_C_SEARCHED:
        stable = f"is stable for every c the search tries, up to {CRITICAL_C_SEARCHED:g}"
    else:
        stable = f"is stable for c < {c_star:.3f}"
    console.print(f"{scenario.arm.name}: AFC (Kp = {gains.kp:g} s^-2, Kd = {gains.kd:g} s^-1, Kc = {gains.kc:g}, "
                  f"h = {scenario.simulation.control_period_s:g} s){chain} {stable} by the linearised loop over "
                  f"{samples} poses; one-step-delay bound {bound:.3f}", markup=False, highlight=False, soft_wrap=True)
    left_out = _left_out_of_the_loop(scenario)
    if left_out:
        console.print(f"left out of the linearised loop (not linear): {left_out}", markup=False, highlight=False)


def _loop_sensors_text(sensors: LoopSensors) -> str:
    """'delay of 2 periods, differenced velocity, ...': the linear parts of a chain that critical-c models."""
    parts = [f"delay of {sensors.delay_periods} period{'s' * (sensors.delay_periods != 1)}"] if sensors.delay_periods \
        else []
    if sensors.differenced_velocity:
        parts.append("differenced velocity")
    if sensors.acceleration_sections:
        parts.append(f"acceleration low-pass ({sensors.acceleration_sections} x {sensors.acceleration_cutoff_hz:g} Hz)")
    if sensors.torque_sections:
        parts.append(f"torque low-pass ({sensors.torque_sections} x {sensors.torque_cutoff_hz:g} Hz)")
    if sensors.matched_filter:
        parts.append("matched filter")
    return ", ".join(parts)


def _left_out_of_the_loop(scenario: Scenario) -> str:
    """The sensor and drive settings of a scenario (from a preset) that the linearised loop does not model."""
    modelled = {name.split(".", 1)[1] for name in CRITICAL_C_PARAMETERS if name.startswith("sensors.")}
    default_sensors, default_actuator = SensorSettings().values(), ActuatorSettings().values()
    given = [f"sensors.{k}={format_value(v)}" for k, v in scenario.sensors.values().items()
             if k not in modelled and k != "seed" and v != default_sensors[k]]
    given += [f"actuator.{k}={format_value(v)}" for k, v in scenario.actuator.values().items()
              if v != default_actuator[k]]
    return ", ".join(given)


def _error(message: object) -> None:
    """Print an error as one line on stderr."""
    print("afc-mujoco: error: " + " / ".join(line.strip() for line in str(message).splitlines() if line.strip()),
          file=sys.stderr)


# Options of earlier versions and what each became (README, 'Renamed options')
RENAMED_OPTIONS = {
    "--c": "-p afc.c=...", "--kc": "-p afc.kc=...", "--feedforward": "-p afc.feedforward=true",
    "--kp": "-p afc.kp=... (or pd.kp, ...)", "--kd": "-p afc.kd=... (or pd.kd, ...)",
    "--torque-nm": "-p torque.torque_nm=T1;T2", "--harmonic-amplitude": "-p harmonic.amplitude_n=...",
    "--harmonic-frequency": "-p harmonic.frequency_rad_s=...", "--spring-stiffness": "-p spring.stiffness_n_per_m=...",
    "--spring-anchor": "-p spring.anchor_m=X;Y", "--inertia-model": "-p afc.model=...",
}


# run's and bench's settings of their own that sweep takes as parameters
SWEPT_SETTINGS = {"--duration": "duration_s", "--timestep": "timestep_s", "--integrator": "integrator",
                  "--sensors": "sensors"}


def _usage_message(error: Exception, message: str) -> str:
    """Click's message; for an unknown option that is an option of afc-mujoco itself given after the command
    (`sweep --engine compiled`, for which click suggests one of the command's options), where it goes; for an
    option of an earlier version, what it became; for a setting of run's that sweep takes as a parameter, which."""
    unknown = getattr(error, "option_name", None) if type(error).__name__ == "NoSuchOption" else None
    command = getattr(getattr(error, "ctx", None), "info_name", None) or "COMMAND"
    if unknown in RENAMED_OPTIONS:
        return f"{unknown} is an option of earlier versions: it became {RENAMED_OPTIONS[unknown]}"
    if command == "sweep" and unknown in SWEPT_SETTINGS:
        return f"sweep takes {unknown} as -p {SWEPT_SETTINGS[unknown]}=VALUES (one value, a list or a range)"
    if unknown == "--version":
        return "--version is an option of afc-mujoco itself: afc-mujoco --version"
    if unknown == "--engine":
        return f"--engine is an option of afc-mujoco itself: give it before the command, as in afc-mujoco --engine ... {command}"
    return message


def main() -> None:
    """Console entry point: bad input is one line on stderr and exit code 2, never a traceback.

    So is what the machine refuses mid-way: memory, or a file system error (a full disk).
    """
    silence_mujoco_warnings()  # a diverging arm is reported unstable, not warned about
    try:
        code = app(standalone_mode=False)
    except Interrupted as stop:  # Ctrl-C, with what was kept (a sweep's finished batches)
        print(f"afc-mujoco: {stop}", file=sys.stderr)
        sys.exit(130)
    except AfcMujocoError as error:
        _error(error)
        sys.exit(2)
    except MemoryError:
        _error("out of memory: run fewer scenarios, shorter or with longer steps (or --no-record)")
        sys.exit(2)
    except OSError as error:  # what the recording and result writers did not turn into an OutputError
        _error(f"{error.strerror or error}" + (f": '{error.filename}'" if error.filename else ""))
        sys.exit(2)
    except typer.Abort:
        print("afc-mujoco: aborted", file=sys.stderr)
        sys.exit(130)
    except typer.TyperException as error:  # click's usage errors: bad option names and values
        message = error.format_message() if hasattr(error, "format_message") else str(error)
        if type(error).__name__ == "NoArgsIsHelpError":  # bare `afc-mujoco`: the message is the help
            print(message)
        else:
            _error(_usage_message(error, message))
        sys.exit(getattr(error, "exit_code", 2))
    except Exception as error:  # a user's own part failing is an error of its input; this package's keep their traceback
        failure = part_failure(error)
        if failure is None:
            raise
        _error(failure)
        sys.exit(2)
    if code == 130:  # typer's answer to Ctrl-C: whatever ran has cleaned up after itself
        print("afc-mujoco: aborted", file=sys.stderr)
    sys.exit(code if isinstance(code, int) else 0)
