"""The compiled step loop of one batch: its source generated from the batch's parts, compiled once, cached.

A batch's parts (each controller group's law, the per-step disturbances' laws, the track error's
law) are known when the batch is built. `source_of` writes a loop that calls exactly those laws,
in the order the numpy path (`sim.simulation._Kernel.step`) calls them, from step k0 to k1 with no
Python in between. The loop leaves to Python only what is rare: an arm breaking a divergence rule
(the loop returns where it stopped; Python freezes the arm and calls it again to go on).

The source goes to a file in the cache folder named by a hash of itself and of the laws' source
files, so numba's cache (`cache=True`) keeps the machine code between runs and a changed law
gives a new file. Compilation cost is paid once per distinct set of parts and machine.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import mujoco

from afc_mujoco.kernel import law as law_module
from afc_mujoco.kernel import mujoco_c, steps
from afc_mujoco.kernel.law import LAW_FILES, EngineError, register_laws
from afc_mujoco.sensors import chain

CACHE_VARIABLE = "AFC_MUJOCO_CACHE"
CONTINUE, CHECK_CURRENT, CHECK_STATE, NEED_NOISE, CHECK_MOTION = 0, 1, 2, 3, 4  # why run_steps stopped
# (CHECK_MOTION: as CHECK_STATE, found before the track error of the state was computed)


@dataclass(frozen=True)
class LoopParts:
    """What the generated loop calls: each controller group's law and, if any, its `commanded` law; the
    per-step disturbances' laws; the track error's law; whether it writes traces; each group's signals."""

    currents: tuple[Callable[..., object], ...]
    commanded: tuple[Callable[..., object] | None, ...]
    appliers: tuple[Callable[..., object], ...]
    tracking: Callable[..., object]
    traced: bool
    signals: tuple[tuple[bool, bool], ...]  # per group: (estimate, inertia) arrays exposed
    measured: bool  # a sensor chain between the arm and the controllers
    split: str | None = None  # the integrator, where a control instant's mj_step is split around the controls
    placed: Callable[..., object] | None = None  # with split: `tracking` reading the tip as mj_step1 placed it


# The rest of mj_step after mj_step1 and the controls, per integrator: what mj_step does, in its order
# (tests/test_kernel.py checks the two bit for bit for every integrator, with and without a delayed drive).
_REST_OF_STEP = {
    "rk4": "mj_RungeKutta(model, data, 4)",
    "euler": "mj_Euler(model, data)",
    "implicit": "mj_implicit(model, data)",
    "implicitfast": "mj_implicit(model, data)",
}
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


def _step_source(split: str | None, placed: bool) -> tuple[str, str]:
    """The loop's lines that start a control instant, and those that step the plant (at 12 spaces).

    Split: at a control instant, `mj_step1` first (positions and velocities: the plant's d.M at its state,
    which the controllers' H then reads, `controllers/dynamics.py`), the rest of the step after the controls;
    an arm frozen at that instant (phase 1) has a new state, so `mj_step1` runs again. Else `mj_step`.
    Placed: the `mj_step1` of an instant may have run already, at the end of the step before (`fresh`)."""
    if split is None:
        return "", "            mj_step(model, data)\n"
    if split not in _REST_OF_STEP:
        raise ValueError(f"no split step for the integrator '{split}'")
    start = ("            if not fresh:\n"
             "                mj_step1(model, data)\n"
             "            fresh = False\n") if placed else "            mj_step1(model, data)\n"
    step = ("            if k % substeps == 0:\n"
            "                if phase == 1:\n"
            "                    mj_step1(model, data)\n"
            f"                mj_forwardSkip(model, data, {_STAGE_VEL}, 0)\n"
            "                mj_checkAcc(model, data)\n"
            f"                {_REST_OF_STEP[split]}\n"
            "            else:\n"
            "                mj_step(model, data)\n")
    return start, step


def _name(fn: Callable[..., object]) -> tuple[str, str]:
    return fn.__module__, fn.__qualname__


MAX_LAW_ARGUMENTS = 30  # beyond it Python compiles a call as f(*args), which numba does not inline


def _call(fn: str, given: list[str], law: Callable[..., object], spread: str) -> str:
    """`fn(given…, spread[0], spread[1], …)`: law's arguments after the given ones taken from the tuple
    `spread` one by one, as many as law has parameters left (numba inlines a law only into a call
    without *args)."""
    parameters = inspect.signature(law).parameters.values()
    if any(p.kind not in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in parameters):
        raise EngineError(f"the law {law.__qualname__} takes *args, **kwargs or keyword-only arguments")
    if len(parameters) > MAX_LAW_ARGUMENTS:
        raise EngineError(f"the law {law.__qualname__} takes {len(parameters)} arguments: the compiled loop "
                          f"inlines laws of at most {MAX_LAW_ARGUMENTS} (pass a tuple and unpack it inside)")
    rest = [f"{spread}[{i}]" for i in range(len(parameters) - len(given))]
    return f"{fn}({', '.join([*given, *rest])})"


def source_of(parts: LoopParts) -> str:
    """The Python source of `run_steps` for these parts (see the module docstring)."""
    imports: dict[tuple[str, str], str] = {}

    def alias(fn: Callable[..., object]) -> str:
        key = _name(fn)
        if key not in imports:
            imports[key] = f"law_{len(imports)}"
        return imports[key]

    views, control, limited, trace = [], [], [], []
    for g, currents in enumerate(parts.currents):
        views.append(f"    a, b = groups[{g}, 0], groups[{g}, 1]  # group {g}'s arms: views made once\n"
                     f"    seen_q_{g}, seen_qd_{g}, seen_qdd_{g}, seen_torque_{g} = (seen_q[a:b], seen_qd[a:b], "
                     f"seen_qdd[a:b], seen_torque[a:b])\n"
                     f"    command_{g} = command[a:b]\n")
        given = [f"seen_q_{g}", f"seen_qd_{g}", f"seen_qdd_{g}", f"seen_torque_{g}", "ref_q[k]", "ref_qd[k]", "ref_qdd[k]"]
        control.append(f"            command_{g}[:, :] = {_call(alias(currents), given, currents, f'controller_{g}')}\n")
        commanded = parts.commanded[g]
        if commanded is not None:
            limited.append(f"                {_call(alias(commanded), [f'command_{g}'], commanded, f'commanded_{g}')}\n")
        exposed = [rows for rows, flag in zip(("estimate_rows", "inertia_rows"), parts.signals[g]) if flag]
        for position, rows in enumerate(exposed):  # signals_g holds the exposed arrays in this order
            trace.append(f"        {rows}[k, groups[{g}, 0]:groups[{g}, 1]] = signals_{g}[{position}]\n")
    appliers = "".join(f"            {_call(alias(fn), ['k', 'k * h'], fn, f'applier_{i}')}\n"
                       for i, fn in enumerate(parts.appliers))
    tracking = alias(parts.tracking)
    n_groups, n_appliers = len(parts.currents), len(parts.appliers)
    arguments = ", ".join([*(f"controller_{g}" for g in range(n_groups)),
                           *(f"commanded_{g}" for g in range(n_groups)), *(f"signals_{g}" for g in range(n_groups)),
                           *(f"applier_{i}" for i in range(n_appliers))])
    traced = (f"        {_call('write_trace', ['k', 'ctrl', 'torque_m', 'q', 'qd', 'error'], steps.write_trace, 'trace_rows')}\n"
              + "".join(trace)) if parts.traced else ""
    measure = (f"            if {_call('needs_noise', [], chain.needs_noise, 'noise_state')}:\n"
               f"                return k, {NEED_NOISE}\n"
               "            measure(k // substeps, q, qd, torque_m, chain_arguments)\n"
               ) if parts.measured else ""
    if parts.measured and parts.traced:
        traced += (f"        {_call('write_measurement', ['k', 'seen_qdd', 'seen_torque'], steps.write_measurement, 'measurement_rows')}"
                   "\n")
    placed = parts.placed if parts.split is not None else None
    start_instant, step_plant = _step_source(parts.split, placed is not None)
    track_given = ["q", "ref_end_point[k + 1]", "error"]
    if placed is not None:  # the next instant's mj_step1 now: it places the tip at the new state (no mj_kinematics); the
        # state's rules that need no tip go first, since mj_step1 resets the whole batch on a non-finite state
        track = (f"            if (k + 1) % substeps == 0:\n"
                 f"                if not motion_within(q, qd, max_speed):\n"
                 f"                    return k, {CHECK_MOTION}\n"
                 f"                mj_step1(model, data)\n"
                 f"                fresh = True\n"
                 f"                {_call(alias(placed), track_given, placed, 'track_arguments')}\n"
                 f"            else:\n"
                 f"                {_call(tracking, track_given, parts.tracking, 'track_arguments')}\n")
    else:
        track = f"            {_call(tracking, track_given, parts.tracking, 'track_arguments')}\n"
    fresh = ("    fresh = False  # whether the plant's mj_step1 has run at its state already (on entry: never assumed)\n"
             if placed is not None else "")
    lent = ", ".join(["state", "groups", "trace_rows", "estimate_rows", "inertia_rows", "track_arguments", "seen",
                      "chain_arguments", "noise_state", "measurement_rows", arguments or "_"])  # the caller's: borrowed
    header = "".join(f"from {module} import {qualname} as {name}\n" for (module, qualname), name in imports.items())
    return f'''"""Generated by afc_mujoco.kernel.loop for one set of parts; do not edit (the cache rewrites it)."""
import numba
import numpy as np
from afc_mujoco.kernel.borrow import borrowed
from afc_mujoco.kernel.mujoco_c import mj_checkAcc, mj_Euler, mj_forwardSkip, mj_implicit, mj_RungeKutta, mj_step, mj_step1
from afc_mujoco.kernel.steps import (add_errors, drive, motion_within, read_sensors, state_within, within,
                                     write_measurement, write_trace, zero_rows)
from afc_mujoco.sensors.chain import measure, needs_noise
{header}

@numba.njit(cache=True, nogil=True)
def run_steps(k0, k1, phase, any_frozen, {lent}):
    ({lent},) = borrowed(({lent},))  # owned by the caller until it returns: not counted (kernel/borrow.py)
    (model, data, q, qd, ctrl, command, qdd_m, torque_m, last_qd, last_q, ref_q, ref_qd, ref_qdd, ref_end_point,
     substeps, period, h, low_limits, limits, limited, lagged, lag_step, beta, no_lag, current_high, current_low,
     in_order, sensor_torque, sensordata, sensor_adr, frozen, error, total, total_sq, maximum, count, max_current,
     max_speed, max_error) = state
    seen_q, seen_qd, seen_qdd, seen_torque = seen
{"".join(views)}    k = k0
{fresh}    while k < k1:
        if phase == 0 and k % substeps == 0:
{start_instant}{measure}{"".join(control)}            if limited:
                np.clip(command, low_limits, limits, command)
{"".join(limited)}            if any_frozen:
                zero_rows(command, frozen)
            if not within(command, max_current):
                return k, {CHECK_CURRENT}
        if phase <= 1:
            drive(command, ctrl, lagged, lag_step, beta, no_lag, current_high, current_low)
{appliers}            last_q[:, :] = q
{step_plant}            read_sensors(k, substeps, period, in_order, sensor_torque, sensordata, sensor_adr, torque_m, qd,
                         last_qd, qdd_m)
{track}            if any_frozen:
                zero_rows(error, frozen)
            if not state_within(qd, max_speed, error, max_error):
                return k, {CHECK_STATE}
        add_errors(error, total, total_sq, maximum, count)
{traced}        phase = 0
        k += 1
    return k1, {CONTINUE}
'''


def cache_folder() -> Path:
    """Where generated loops and numba's machine code live: $AFC_MUJOCO_CACHE, else the user's cache folder."""
    given = os.environ.get(CACHE_VARIABLE)
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "afc-mujoco" / "kernels"


def _fingerprint(parts: LoopParts) -> str:
    """A hash of everything the compiled code depends on: the package's files that define laws (laws call
    laws), the files of the parts' own laws (a user's), the loop's own modules, and the library versions."""
    import numba

    from afc_mujoco.kernel import borrow  # imports numba: only where the compiled loop is built

    digest = hashlib.sha256(f"{mujoco.__version__} {numba.__version__} {sys.version}".encode())
    package = Path(inspect.getfile(law_module)).parent.parent
    own = {Path(__file__), *(Path(inspect.getfile(module)) for module in (law_module, mujoco_c, borrow))}
    built_in = {Path(file) for file in LAW_FILES if Path(file).is_relative_to(package)}
    given = {Path(fn.__code__.co_filename) for fn in (*parts.currents, *parts.appliers, parts.tracking,
                                                     *(c for c in parts.commanded if c is not None))}
    for file in sorted({*own, *built_in, *given}):
        digest.update(file.read_bytes())
    return digest.hexdigest()[:16]


@contextlib.contextmanager
def cheap_optimisation() -> Iterator[None]:
    """LLVM at -O1 while a loop compiles, unless NUMBA_OPT is set: it compiles in about half the time of
    numba's default -O3 and ran as fast here (to compare: `NUMBA_OPT=3 python benchmarks/bench_speed.py`,
    whose compile figure uses an empty cache); floating-point semantics are the same at every level."""
    from numba.core import config

    if "NUMBA_OPT" in os.environ:  # the user's choice stands
        yield
        return
    default = config.OPT  # type: ignore[attr-defined]
    config.OPT = type(default)(1)  # type: ignore[attr-defined]
    try:
        yield
    finally:
        config.OPT = default  # type: ignore[attr-defined]


_LOADED: dict[str, Callable[..., tuple[int, int]]] = {}
_compiled_s = [0.0]  # this process's time spent compiling loops [s]


def say_on_a_terminal(note: str) -> None:
    """How a compile is told by default: a line on stderr if it is a terminal (tests and logs stay quiet)."""
    if sys.stderr.isatty():
        print(note, file=sys.stderr, flush=True)


# Called with a line to show when a loop is about to compile (sweep workers: sent to the parent, which says it once).
tell_compiling: Callable[[str], None] = say_on_a_terminal


def compile_time_s() -> float:
    """Seconds this process has spent compiling loops whose machine code was not in the cache."""
    return _compiled_s[0]


def prepared_loop(parts: LoopParts, *arguments: object) -> Callable[..., tuple[int, int]]:
    """The compiled `run_steps` for these parts, its machine code compiled (or loaded) now by a call of no
    step with the arguments of the batch's calls after k0 = k1 = 0: compiling time is counted apart
    (`compile_time_s`), and told (`tell_compiling`)."""
    loop, cached = _compiled_loop(parts)
    start = time.perf_counter()
    if not cached:
        tell_compiling(f"afc-mujoco: compiling the simulation loop for these parts, once (cached in {cache_folder()}; "
                       "about 20-40 s)...")
    with cheap_optimisation():
        loop(0, 0, *arguments)
    if not cached:
        _compiled_s[0] += time.perf_counter() - start
    return loop


def _compiled_loop(parts: LoopParts) -> tuple[Callable[..., tuple[int, int]], bool]:
    """The `run_steps` for these parts, and whether its machine code is in memory or numba's cache already."""
    register_laws()
    source = source_of(parts)
    key = hashlib.sha256((source + _fingerprint(parts)).encode()).hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key], True
    folder = cache_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"loop_{key}.py"
        if not path.exists() or path.read_text() != source:
            _write_atomically(path, source)
    except OSError:  # no cache folder to write: compile in a temporary one (no caching between runs)
        folder = Path(tempfile.mkdtemp(prefix="afc-mujoco-kernels-"))
        path = folder / f"loop_{key}.py"
        _write_atomically(path, source)
    spec = importlib.util.spec_from_file_location(f"afc_mujoco_loop_{key}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # numba's cache imports it by name when it loads the machine code
    spec.loader.exec_module(module)
    _LOADED[key] = module.run_steps
    cached = any((folder / "__pycache__").glob(f"{path.stem}.run_steps-*.nbi"))  # numba's index of the machine code
    return module.run_steps, cached


def _write_atomically(path: Path, text: str) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(text)
    os.replace(temporary, path)
