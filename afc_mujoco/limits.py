"""What a run may cost on this machine, checked before it starts: scenarios, steps, memory, disk, workers.

| limit | value |
| --- | --- |
| scenarios of one sweep (or of one bench's field) | `MAX_SCENARIOS` |
| memory a run is estimated to need | `MEMORY_FRACTION` of this machine's physical memory |
| disk a recording is estimated to need | the free space of its folder |
| local worker processes | this machine's cores (`os.cpu_count()`) |

The estimates count what the simulation keeps (measured with tracemalloc and the processes'
peak resident memory on bench's cases, then rounded up):

| what is kept | bytes |
| --- | --- |
| per step of a batch, traces or not (the joint reference its arms share) | `STEP_BYTES` |
| per arm-step with traces or a recording (traces here, blocks in the recording process) | `RECORDED_ARM_STEP_BYTES` |
| per arm-step of a recording file on disk | `RECORDING_FILE_ARM_STEP_BYTES` (+ `RECORDING_FILE_BYTES`) |
| per scenario of a sweep (its point, scenario, records and rows in the calling process) | `SCENARIO_BYTES` |

A step count is computed as duration / timestep in floating point, so that a run whose count
would overflow an integer (1e300 s at 1e-300 s) is refused like any other that is too large;
`check_steps` is what the sweep parameters check before they build a Scenario (which counts its
steps in integers).
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.sim.scenario import Scenario, SimulationSettings

MAX_SCENARIOS = 100_000
MEMORY_FRACTION = 0.5
STEP_BYTES = 256
RECORDED_ARM_STEP_BYTES = 384
RECORDING_FILE_ARM_STEP_BYTES = 256
RECORDING_FILE_BYTES = 4 << 20
SCENARIO_BYTES = 16 << 10
_FALLBACK_MEMORY_BYTES = 8 << 30  # where the physical memory cannot be read (no os.sysconf)


class LimitError(AfcMujocoError, ValueError):
    """A run or sweep larger than this machine can take: the message gives its size and the limit."""


def physical_memory_bytes() -> int:
    """This machine's physical memory [bytes] (a fixed guess where the system does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return _FALLBACK_MEMORY_BYTES


def memory_limit_bytes() -> int:
    """The memory a run may be estimated to need [bytes]: MEMORY_FRACTION of physical memory."""
    return int(physical_memory_bytes() * MEMORY_FRACTION)


def size_text(n_bytes: float) -> str:
    """n_bytes as '1.2 GB' (decimal units, up to TB; beyond, as '2.6e+18 B')."""
    if n_bytes >= 1e15:
        return f"{n_bytes:.2g} B"
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.1f} {unit}"
    return f"{n_bytes:.0f} B"


def steps(settings: SimulationSettings) -> float:
    """Steps of a scenario (duration / timestep), a float: infinite where the count would overflow."""
    return settings.duration_s / settings.timestep_s


def check_scenario_count(count: int, what: str = "the sweep") -> None:
    """Refuse more than MAX_SCENARIOS scenarios (count before they are built)."""
    if count > MAX_SCENARIOS:
        raise LimitError(f"{what} has {count:,} combinations of parameters, more than the {MAX_SCENARIOS:,} "
                         "scenarios a run may have: give fewer values, or split it into several sweeps")


def _groups(scenarios: Sequence[Scenario]) -> dict[SimulationSettings, int]:
    """Arms per simulation setting (each setting is a batch of its own, or several)."""
    arms: dict[SimulationSettings, int] = {}
    for scenario in scenarios:
        arms[scenario.simulation] = arms.get(scenario.simulation, 0) + 1
    return arms


def _refuse_memory(needed: float, what: str, advice: str) -> None:
    limit = memory_limit_bytes()
    if not needed <= limit:  # NaN and inf are refused too
        need = f"about {size_text(needed)} of memory" if math.isfinite(needed) else "more memory than any machine has"
        raise LimitError(f"{what} needs {need}, more than the {size_text(limit)} "
                         f"this machine allows ({MEMORY_FRACTION:.0%} of its {size_text(physical_memory_bytes())}): "
                         f"{advice}")


def check_run(scenarios: Sequence[Scenario], *, record: bool, out: Path | None = None) -> None:
    """Refuse a bench or run (scenarios simulated here, with traces if record) too large for this machine.

    Memory: STEP_BYTES per step, and RECORDED_ARM_STEP_BYTES per arm-step if record. Disk (when
    record and out are given): the recording's estimated size against the free space of out.
    """
    needed = 0.0
    arm_steps = 0.0
    for settings, arms in _groups(scenarios).items():
        n = steps(settings)
        needed += n * STEP_BYTES + (arms * n * RECORDED_ARM_STEP_BYTES if record else 0.0)
        arm_steps += arms * n
    shown = f"{len(scenarios)} scenario{'s' if len(scenarios) != 1 else ''} of {_steps_text(scenarios)}"
    advice = "shorten --duration, lengthen --timestep" + (", or add --no-record" if record else "")
    _refuse_memory(needed, f"a run of {shown}", advice)
    if record and out is not None:
        check_disk(out, RECORDING_FILE_BYTES + arm_steps * RECORDING_FILE_ARM_STEP_BYTES)


def check_sweep(batch_steps: Sequence[tuple[int, float]], workers: int) -> None:
    """Refuse a sweep too large for this machine; batch_steps: (arms, steps) of each batch.

    Memory: SCENARIO_BYTES per scenario here, and STEP_BYTES per step of the `workers` largest
    batches, which run at the same time.
    """
    scenarios = sum(arms for arms, _ in batch_steps)
    running = sorted((n for _, n in batch_steps), reverse=True)[:max(workers, 1)]
    needed = scenarios * SCENARIO_BYTES + sum(running) * STEP_BYTES
    longest = running[0] if running else 0.0
    _refuse_memory(needed, f"a sweep of {scenarios:,} scenarios (the longest {longest:.3g} steps) on {workers} "
                   f"worker{'s' if workers != 1 else ''}",
                   "give fewer scenarios, shorter durations or longer steps, or fewer --workers")


def check_steps(settings: SimulationSettings) -> None:
    """Refuse settings whose step count alone needs more memory than this machine allows (or overflows)."""
    _refuse_memory(steps(settings) * STEP_BYTES, f"a scenario of {_steps_of(settings)}",
                   "shorten duration_s or lengthen timestep_s")


def check_disk(out: Path, needed: float) -> None:
    """Refuse writing about `needed` bytes into out (or its nearest existing parent) when it has less free."""
    place = Path(out).absolute()
    while not place.exists() and place != place.parent:
        place = place.parent
    try:
        free = shutil.disk_usage(place).free
    except OSError:
        return  # nothing to measure: writing will say what is wrong
    if needed > free:
        raise LimitError(f"the recording would take about {size_text(needed)}, and '{out}' has {size_text(free)} "
                         "free: add --no-record, shorten the run, or choose another --out")


def local_workers(requested: int) -> tuple[int, str | None]:
    """Worker processes for this machine: requested, at most its cores; and a note when capped."""
    cores = os.cpu_count() or 1
    if requested <= cores:
        return requested, None
    return cores, f"--workers {requested} is more than this machine's {cores} cores: using {cores}"


def _steps_text(scenarios: Sequence[Scenario]) -> str:
    return ", ".join(_steps_of(settings) for settings in _groups(scenarios))


def _steps_of(settings: SimulationSettings) -> str:
    count = steps(settings)
    counted = f"{count:.3g} steps" if math.isfinite(count) else "more steps than a float counts"
    return f"{counted} ({settings.duration_s:g} s at {settings.timestep_s:g} s)"
