"""Make the source tree importable when pytest is run without installing the package."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


@pytest.fixture
def run_cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]):
    """Run the `afc-mujoco` entry point in-process: run_cli(*args) -> (exit code, stdout, stderr)."""
    from afc_mujoco.cli.app import main

    def invoke(*args: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["afc-mujoco", *args])
        # the command sets AFC_MUJOCO_ENGINE for its batches (and sweep workers): undone after the test
        monkeypatch.setenv("AFC_MUJOCO_ENGINE", os.environ.get("AFC_MUJOCO_ENGINE", "auto"))
        with pytest.raises(SystemExit) as exit_info:
            main()
        out, err = capsys.readouterr()
        code = exit_info.value.code
        return (code if isinstance(code, int) else 1), out, err

    return invoke


@pytest.fixture(autouse=True)
def isolated_registries(monkeypatch: pytest.MonkeyPatch):
    """Parts a test registers (a user's controller from a file), and the modules it imports for them,
    are gone after it: later tests see only the built-in parts (sweep columns follow the registry)."""
    from afc_mujoco.controllers import CONTROLLERS
    from afc_mujoco.disturbances import DISTURBANCES

    for registry in (CONTROLLERS, DISTURBANCES):
        for state in ("_parts", "_references"):  # what it knows, and the references it has loaded
            if hasattr(registry, state):
                monkeypatch.setattr(registry, state, dict(getattr(registry, state)))
    before = set(sys.modules)
    yield
    for name in set(sys.modules) - before:
        if name.startswith(("afc_mujoco_user_", "user_parts_")):
            del sys.modules[name]
