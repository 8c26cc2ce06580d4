"""The user's own parts (controllers and disturbances given as `file.py:Class` or `module:Class`): loading in
another process the ones loaded in this one (a sweep's worker, the recording process: their parameters are
pickled by reference to the class, so the other process must load them before it unpickles), and saying
in one line where one of them failed."""

from __future__ import annotations

from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.disturbances import DISTURBANCES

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
    """One line for an exception raised in the code of a part defined outside this package: which part, the
    innermost line of its code on the traceback [file:line], the exception; None if no frame of the
    traceback is in such a part's module (a failure of this package's own, which keeps its traceback)."""
    modules = {module: (registry.kind, cls) for registry in (CONTROLLERS, DISTURBANCES)
               for module, cls in registry.outside_parts().items()}
    where = None
    trace = error.__traceback__
    while trace is not None:
        module = trace.tb_frame.f_globals.get("__name__")
        if module in modules:
            where = (modules[module], trace.tb_frame.f_code.co_filename, trace.tb_lineno)
        trace = trace.tb_next
    if where is None:
        return None
    (kind, cls), file, line = where
    message = (str(error).splitlines() or [""])[0]
    return (f"the {kind} '{getattr(cls, 'name', cls.__name__)}' failed at {file}:{line}: {type(error).__name__}"
            + (f": {message}" if message else ""))
