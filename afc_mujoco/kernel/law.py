"""`law`: a numpy function that the compiled loop can inline, and which path a run takes.

A law is written once, in numpy calls that numba also compiles (outputs passed positionally,
`np.subtract(a, b, out)`, assignments to slices, `x[:, :] = …`). From Python it is the plain function, so the
numpy path runs exactly the numpy code; inside numba-compiled code it is compiled with its caller
(`numba.extending.register_jitable`, done by `register_laws` before a loop compiles, so that runs on
the numpy path never import numba). Without numba (the `fast` extra) `law` changes nothing.

Laws are inlined where they are called (numba's `inline="always"`): the loop is one function, whose
arrays are not reference-counted at every call of a law (`NRT_incref`/`NRT_decref`, counted per step by
benchmarks/loop_refcounts.py), at the price of a longer first compilation; the loop borrows its arrays from its
caller (`kernel/borrow.py`), so its views and tuple reads are not counted either. Two rules follow from
numba's inliner. A call has no *args and at most 30 arguments: a law given more takes a tuple and
unpacks it. A law applies no operator in place to a bare name (`x += y`): numba's dead-code pass after
inlining drops such a statement when x is not used afterwards and numba cannot see that x is an
argument's array (one unpacked from a tuple, say), silently; `np.add(x, y, x)` is the same operation and
is never dropped. `register_laws` refuses a law that does (`refuse_in_place_names`).
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import inspect
import os
import textwrap
from collections.abc import Callable
from pathlib import Path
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


def refuse_in_place_names(fn: Callable[..., object]) -> None:
    """Raise EngineError if fn's source applies an operator in place to a bare name (`x += y`; see the module
    docstring). A function whose source Python cannot find is not checked."""
    try:
        lines, first = inspect.getsourcelines(fn)
    except (OSError, TypeError):
        return
    for node in ast.walk(ast.parse(textwrap.dedent("".join(lines)))):
        if isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
            where = f"{Path(fn.__code__.co_filename).name}:{first + node.lineno - 1}"
            x, y, ufunc = node.target.id, ast.unparse(node.value), _UFUNCS.get(type(node.op), "np.<ufunc>")
            raise EngineError(f"the law {fn.__qualname__} ({where}) writes `{ast.unparse(node)}`: write "
                              f"{ufunc}({x}, {y}, {x}) (numba's inlining may drop an in-place operator on a name)")


_UFUNCS = {ast.Add: "np.add", ast.Sub: "np.subtract", ast.Mult: "np.multiply", ast.Div: "np.divide"}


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
        refuse_in_place_names(fn)
        register_jitable(inline="always")(fn)  # returns the plain function; compiled code sees its overload
    _REGISTERED[0] = len(_LAWS)
    while _PRIMITIVES:
        fn, compiled = _PRIMITIVES.pop()
        refuse_in_place_names(compiled)
        overload(fn, inline="always")(_typing_of(compiled))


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
