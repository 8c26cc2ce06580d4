"""MuJoCo's C functions as laws call them: with the addresses of an MjModel and an MjData.

From Python each is a ctypes call into the `libmujoco.so` that ships in the mujoco wheel (the
library the Python bindings use, so the same code and numbers); inside compiled code it is a
direct call of the C symbol, which numba links by name, so compiled loops can be cached.
Pointers are plain integers: `MjModel._address`, `MjData._address`, `array.ctypes.data`.
"""

from __future__ import annotations

import contextlib
import ctypes
import threading
from collections.abc import Iterator
from pathlib import Path

import mujoco


def _library_path() -> str:
    folder = Path(mujoco.__file__).parent
    libraries = sorted([*folder.glob("libmujoco.so*"), *folder.glob("libmujoco*.dylib"), *folder.glob("mujoco*.dll")])
    if not libraries:
        raise ImportError(f"no MuJoCo library (libmujoco.so) beside {mujoco.__file__}")
    return str(libraries[0])


_PATH = _library_path()
_LIBRARY = ctypes.CDLL(_PATH)
_TIME_CALLBACK = ctypes.c_void_p.in_dll(_LIBRARY, "mjcb_time")  # MuJoCo's clock for its profiling timers


class _Timers:
    """How many timers_off blocks run (threads may overlap them), and the clock to set back after the last."""

    lock = threading.Lock()
    depth = 0
    clock: int | None = None


@contextlib.contextmanager
def timers_off() -> Iterator[None]:
    """MuJoCo's profiling timers (`d.timer`) off while the block runs, as they are in MuJoCo's C library
    until a program sets `mjcb_time`: the Python bindings set it to a clock whose two readings per stage
    cost 45 % of a one-arm RK4 `mj_step` on the machine of 2026-12-21 (8.3 µs against 4.7 µs in
    `benchmarks/throughput.py`: bare_timed against bare). Nothing
    here reads the timers, and no number depends on them. `mjcb_time` is one for the process: the first
    block to enter turns the clock off, the last to leave (of blocks overlapping in threads) sets it back."""
    with _Timers.lock:
        if _Timers.depth == 0:
            _Timers.clock = _TIME_CALLBACK.value
            _TIME_CALLBACK.value = None
        _Timers.depth += 1
    try:
        yield
    finally:
        with _Timers.lock:
            _Timers.depth -= 1
            if _Timers.depth == 0:
                _TIME_CALLBACK.value = _Timers.clock


class CFunction:
    """One void MuJoCo function of pointer arguments (and C ints at the positions `ints`)."""

    def __init__(self, symbol: str, n_pointers: int, ints: tuple[int, ...] = ()) -> None:
        self.symbol = symbol
        self.int_positions = ints
        self.n_arguments = n_pointers + len(ints)
        argtypes = [ctypes.c_int if i in ints else ctypes.c_void_p for i in range(self.n_arguments)]
        self._call = ctypes.CFUNCTYPE(None, *argtypes)((symbol, _LIBRARY))

    def __call__(self, *args: int) -> None:
        self._call(*args)


_NUMBA_READY = [False]


def register_c_functions() -> None:
    """Teach numba these functions (by symbol, linked from libmujoco): once, before compiling a loop."""
    if _NUMBA_READY[0]:
        return
    import llvmlite.binding
    from numba.core import types
    from numba.core.imputils import lower_constant
    from numba.extending import typeof_impl

    llvmlite.binding.load_library_permanently(_PATH)

    @typeof_impl.register(CFunction)
    def _typeof(value: CFunction, context: object) -> object:
        arguments = (types.intc if i in value.int_positions else types.voidptr for i in range(value.n_arguments))
        return types.ExternalFunction(value.symbol, types.void(*arguments))

    @lower_constant(types.ExternalFunction)
    def _lower(context, builder, ty, value):  # type: ignore[no-untyped-def]
        return context.get_dummy_value()

    _NUMBA_READY[0] = True


mj_step = CFunction("mj_step", 2)
mj_kinematics = CFunction("mj_kinematics", 2)
mj_comPos = CFunction("mj_comPos", 2)
mj_crb = CFunction("mj_crb", 2)
mj_comVel = CFunction("mj_comVel", 2)
mj_rne = CFunction("mj_rne", 3, ints=(2,))  # (m, d, flg_acc, result)
mj_setConst = CFunction("mj_setConst", 2)
# mj_step in two halves around the controls (the loop's split step, `kernel/loop.py`):
mj_step1 = CFunction("mj_step1", 2)  # checks, position and velocity stages: d.M at the step's state
mj_forwardSkip = CFunction("mj_forwardSkip", 2, ints=(2, 3))  # (m, d, skipstage, skipsensor)
mj_checkAcc = CFunction("mj_checkAcc", 2)
mj_RungeKutta = CFunction("mj_RungeKutta", 2, ints=(2,))  # (m, d, N)
mj_Euler = CFunction("mj_Euler", 2)
mj_implicit = CFunction("mj_implicit", 2)
