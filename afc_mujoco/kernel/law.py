"""`law`: a numpy function that the compiled loop can inline, and which path a run takes.

A law is written once, in numpy calls that numba also compiles (outputs passed positionally,
`np.subtract(a, b, out)`, in-place operators, slices). From Python it is the plain function, so the
numpy path runs exactly the numpy code; inside numba-compiled code it is compiled with its caller
(`numba.extending.register_jitable`, done by `register_laws` before a loop compiles, so that runs on
the numpy path never import numba). Without numba (the `fast` extra) `law` changes nothing.
"""

from __future__ import annotations

import functools
import importlib.util
import os
from collections.abc import Callable
from typing import TypeVar

from afc_mujoco.errors import AfcMujocoError

F = TypeVar("F", bound=Callable[..., object])

ENGINES = ("auto", "compiled", "numpy")
ENGINE_VARIABLE = "AFC_MUJOCO_ENGINE"

def _numba_installed() -> bool:
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # a broken install, or numba blocked (sys.modules["numba"] = None)
        return False


HAVE_NUMBA = _numba_installed()  # numba is not imported until a loop is compiled (0.15 s)

LAW_FILES: set[str] = set()  # the source files that define laws: what compiled loops depend on
_LAWS: list[Callable[..., object]] = []
_REGISTERED = [0]  # how many of _LAWS numba knows


def law(fn: F) -> F:
    """Mark fn as a law: unchanged from Python, compiled into the loop that calls it."""
    LAW_FILES.add(fn.__code__.co_filename)
    _LAWS.append(fn)
    return fn


_PRIMITIVES: list[tuple[Callable[..., object], Callable[..., object]]] = []


def primitive(compiled: Callable[..., object]) -> Callable[[F], F]:
    """Mark fn as a primitive: one operation that numpy and numba each do best their own way (a gather by
    fancy indexing in numpy, a loop in numba), compiled as `compiled`; the two are tested equal."""
    def mark(fn: F) -> F:
        _PRIMITIVES.append((fn, compiled))
        return fn
    return mark


def _typing_of(compiled: Callable[..., object]) -> Callable[..., object]:
    """numba's overload typing function for a primitive: any argument types give `compiled` (whose
    signature it shows, as numba requires of the two)."""
    @functools.wraps(compiled)
    def typing(*args: object) -> Callable[..., object]:
        return compiled
    return typing


def register_laws() -> None:
    """Make every law defined so far known to numba (`register_jitable`), and MuJoCo's C functions: before
    compiling a loop. Imports numba on its first call."""
    from numba.extending import overload, register_jitable

    from afc_mujoco.kernel.mujoco_c import register_c_functions

    register_c_functions()
    for fn in _LAWS[_REGISTERED[0]:]:
        register_jitable(fn)  # returns the plain function; compiled code sees its overload
    _REGISTERED[0] = len(_LAWS)
    while _PRIMITIVES:
        fn, compiled = _PRIMITIVES.pop()
        overload(fn)(_typing_of(compiled))


class EngineError(AfcMujocoError, ValueError):
    """The engine asked for cannot run: an unknown name, compiled without numba, or a batch with a part that
    has no compiled form asked to run compiled."""


def engine(asked: str | None = None) -> str:
    """The engine a run asks for: asked, else AFC_MUJOCO_ENGINE, else "auto" (compiled where numba is installed
    and every part of a batch has a compiled form, numpy otherwise); "compiled" or "numpy" insist."""
    name = (asked if asked is not None else os.environ.get(ENGINE_VARIABLE, "auto")).strip().lower() or "auto"
    if name not in ENGINES:
        where = "engine" if asked is not None else ENGINE_VARIABLE
        raise EngineError(f"{where}={name!r} is not one of {', '.join(ENGINES)}")
    if name == "compiled" and not HAVE_NUMBA:
        raise EngineError("the compiled engine needs numba: pip install 'afc-mujoco[fast]'")
    return name
