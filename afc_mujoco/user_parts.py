"""The user's own parts (controllers and disturbances given as `file.py:Class` or `module:Class`): loading in
another process the ones loaded in this one (a sweep's worker, the recording process: their parameters are
pickled by reference to the class, so the other process must load them before it unpickles), and saying
in one line where one of them failed."""

from __future__ import annotations

from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.disturbances import DISTURBANCES
from afc_mujoco.errors import one_line

LoadedParts = tuple[tuple[str, ...], tuple[str, ...]]  # controllers', disturbances' references


def loaded_parts() -> LoadedParts:
    """References of the user's controllers and disturbances loaded in this process, in load order."""
    return CONTROLLERS.loaded_references(), DISTURBANCES.loaded_references()


def load_parts(parts: LoadedParts) -> None:
    """Load these references here (`Registry.load`; PartError if one cannot be)."""
    controllers, disturbances = parts
    for reference in controllers:
        CONTROLLERS.load(reference)
    for reference in disturbances:
        DISTURBANCES.load(reference)


def part_failure(error: BaseException) -> str | None:
    """One line for an exception raised in the code of a part defined outside this package: which part (the
    one whose method raised it, else every part of that module), the innermost line of that code on the
    traceback [file:line], the exception; None if no frame of the traceback is in such a part's module (a
    failure of this package's own, which keeps its traceback)."""
    modules: dict[str, list[tuple[str, type]]] = {}
    for registry in (CONTROLLERS, DISTURBANCES):
        for cls in registry.outside_parts():
            modules.setdefault(cls.__module__, []).append((registry.kind, cls))
    where = None
    trace = error.__traceback__
    while trace is not None:
        frame = trace.tb_frame
        parts = modules.get(frame.f_globals.get("__name__", ""))
        if parts:
            owner = frame.f_locals.get("self")
            where = ([p for p in parts if isinstance(owner, p[1])] or parts, frame.f_code.co_filename, trace.tb_lineno)
        trace = trace.tb_next
    if where is None:
        return None
    parts, file, line = where
    who = " or ".join(f"the {kind} '{getattr(cls, 'name', cls.__name__)}'" for kind, cls in parts)
    message = one_line(error)
    return f"{who} failed at {file}:{line}: {type(error).__name__}" + (
        "" if message == type(error).__name__ else f": {message}")
