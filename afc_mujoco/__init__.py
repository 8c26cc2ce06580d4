"""afc-mujoco: the Mailah-Hewit-Meeran Active Force Control experiment, rebuilt on MuJoCo.

The Python API (the README's "Python API" section has a runnable example):

| name | what |
| --- | --- |
| `simulate(scenarios, keep_traces=False)` | run scenarios (batched), a `ScenarioResult` each |
| `Scenario`, `SimulationSettings` | a scenario: controller parameters, disturbances, settings |
| `AFCGains`, `PDGains`, `PIDGains`, `CTCGains`, `TDCGains`, `DOBGains` | the built-in controllers' parameters |
| `ConstantTorque`, `HarmonicForce`, `Spring`, `JointFriction`, `PayloadChange` | the built-in disturbances |
| `CONTROLLERS`, `DISTURBANCES`, `Controller`, `Disturbance` | the registries and the base classes of parts |
| `LawController`, `CompiledForm`, `law` | a controller the compiled loop runs too: its law, marked `@law` |
| `run_sweep`, `build_spec`, `LocalExecutor`, `DaskExecutor` | a sweep into a folder, its specification, where it runs |
| `bench_scenarios`, `field_scenarios` | the paper's eight cases; a field of controllers x cases |
| `case_record` | one result as results.json holds it |
| `AfcMujocoError` | the base class of every error a user can cause |
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "simulate": "afc_mujoco.sim.simulation", "ScenarioResult": "afc_mujoco.sim.simulation",
    "Scenario": "afc_mujoco.sim.scenario", "SimulationSettings": "afc_mujoco.sim.scenario",
    "AFCGains": "afc_mujoco.controllers", "PDGains": "afc_mujoco.controllers", "PIDGains": "afc_mujoco.controllers",
    "CTCGains": "afc_mujoco.controllers", "TDCGains": "afc_mujoco.controllers", "DOBGains": "afc_mujoco.controllers",
    "CONTROLLERS": "afc_mujoco.controllers", "Controller": "afc_mujoco.controllers",
    "ConstantTorque": "afc_mujoco.disturbances", "HarmonicForce": "afc_mujoco.disturbances",
    "Spring": "afc_mujoco.disturbances", "JointFriction": "afc_mujoco.disturbances",
    "PayloadChange": "afc_mujoco.disturbances", "DISTURBANCES": "afc_mujoco.disturbances",
    "Disturbance": "afc_mujoco.disturbances",
    "LawController": "afc_mujoco.controllers.base", "CompiledForm": "afc_mujoco.controllers.base",
    "law": "afc_mujoco.kernel.law",
    "run_sweep": "afc_mujoco.sweep.run", "build_spec": "afc_mujoco.sweep.spec",
    "LocalExecutor": "afc_mujoco.sweep.executors", "DaskExecutor": "afc_mujoco.sweep.executors",
    "bench_scenarios": "afc_mujoco.paper.bench", "field_scenarios": "afc_mujoco.paper.bench",
    "case_record": "afc_mujoco.results", "AfcMujocoError": "afc_mujoco.errors",
}
__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """The API's names, imported when first used (so that `import afc_mujoco` stays light)."""
    if name == "__version__":  # importlib.metadata alone takes tens of ms: only when asked
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("afc-mujoco")
        except PackageNotFoundError:  # running from a source tree that was never installed
            return "0.0.0+source"
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'afc_mujoco' has no attribute '{name}'")


def __dir__() -> list[str]:
    """The module's names with the API's lazy ones (tab completion offers them before their first use)."""
    return sorted({*globals(), *__all__})
