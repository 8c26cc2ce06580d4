"""The package's bytecode, written as an install writes it, before a benchmark times new processes.

`pip install .` compiles every module to bytecode (`__pycache__/*.pyc`) when it installs them. An
editable install (`pip install -e .`, how a clone is developed and how these benchmarks run) writes
it on a module's first import instead, and not at all where PYTHONDONTWRITEBYTECODE is set (it
was, on the machine of 2026-12-22): then every new process compiles the package's source again,
about 0.1 s of each `afc-mujoco bench` there (8 alternating pairs with and without the bytecode).
The benchmarks that time commands as new processes call `compile_package` first, so that they time
what an installed package does.
"""

from __future__ import annotations

import compileall
from pathlib import Path

import afc_mujoco


def compile_package() -> bool:
    """Write the bytecode of each module of afc_mujoco whose bytecode is missing or stale; whether all compiled."""
    return bool(compileall.compile_dir(Path(afc_mujoco.__file__).parent, quiet=1))
