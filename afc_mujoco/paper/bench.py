"""The bench: a field of controllers x disturbance cases, run as one batch.

On its defaults it is the paper's experiment, {AFC, PD} x {none, torque, spring, harmonic}.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.kernel.loop import compile_time_s
from afc_mujoco.paper.table import DISTURBANCE_CASES, PAPER_DISTURBANCES, Claim, check_claims, paper_mean_error_m
from afc_mujoco.results import arm_steps_per_s, case_record, record_rows, versions, write_json
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import ScenarioResult, simulate
from afc_mujoco.sweep.parameters import scenarios_of
from afc_mujoco.sweep.spec import build_spec


def bench_scenarios(afc: AFCGains, pd: PDGains, simulation: SimulationSettings) -> list[Scenario]:
    """The paper's eight cases of Table 1 with the given AFC and PD gains and settings."""
    return [
        Scenario(controller=gains, disturbances=PAPER_DISTURBANCES[case], simulation=simulation)
        for gains in (afc, pd)
        for case in DISTURBANCE_CASES
    ]


def field_scenarios(controllers: str, disturbances: str, params: Sequence[str] = ()) -> list[Scenario]:
    """Every controller (comma-separated names or references) under every disturbance case
    (comma-separated; kinds joined by '+'), with parameters NAME=VALUE as a sweep takes them.

    Controllers vary slowest, in the order given. Raises SweepError on a bad name or value, or on a
    parameter that applies to none of the scenarios.
    """
    spec = build_spec(params=[f"controller={controllers}", f"disturbance={disturbances}", *params])
    return scenarios_of(spec.points())


@dataclass(frozen=True)
class RunReport:
    """Results of a set of scenarios and the wall time they took [s]."""

    results: list[ScenarioResult]
    wall_time_s: float
    compile_s: float = 0.0  # of wall_time_s, compiling the loop (machine code not in the cache yet)

    @property
    def arm_steps(self) -> int:
        """Simulated arm-steps (scenarios x steps)."""
        return sum(r.scenario.simulation.n_steps for r in self.results)

    def mean_errors(self) -> dict[tuple[str, str], float | None]:
        """Mean track error [m] by (controller, disturbance); None where unstable."""
        return {
            (r.scenario.controller_name, r.scenario.disturbance_name):
                r.metrics.mean_error_m if r.metrics else None
            for r in self.results
        }

    def claims(self) -> list[Claim]:
        """The paper's claims judged on this run."""
        return check_claims(self.mean_errors())


def run_scenarios(scenarios: list[Scenario], *, keep_traces: bool = False) -> RunReport:
    """Simulate and time a list of scenarios."""
    return timed(lambda: simulate(scenarios, keep_traces=keep_traces))


def timed(simulation: Callable[[], list[ScenarioResult]]) -> RunReport:
    """The results of a simulation call, its wall time and what of it compiled loops [s]."""
    start, compiled = time.perf_counter(), compile_time_s()
    results = simulation()
    return RunReport(results=results, wall_time_s=time.perf_counter() - start, compile_s=compile_time_s() - compiled)


def write_results(report: RunReport, out: Path, *, claims: bool) -> None:
    """results.json (deterministic) and timings.json (wall time) into out."""
    payload: dict[str, Any] = {"versions": versions(), "cases": [paper_record(r) for r in report.results]}
    if claims:
        payload["paper_claims"] = [{"claim": c.text, "holds": c.holds} for c in report.claims()]
    write_json(out / "results.json", payload)
    write_json(out / "timings.json", {
        "wall_time_s": report.wall_time_s,
        "compile_s": report.compile_s,
        "arm_steps": report.arm_steps,
        "arm_steps_per_s": arm_steps_per_s(report.arm_steps, report.wall_time_s, report.compile_s),
        "engine": "+".join(sorted({r.engine for r in report.results})),  # compiled, numpy, or both (batches differ)
    })


def table_rows(report: RunReport) -> list[dict[str, str]]:
    """Printable rows: errors in mm, the paper's mean and our mean over the paper's."""
    return record_rows([paper_record(r) for r in report.results])


def paper_record(result: ScenarioResult) -> dict[str, Any]:
    """A result's record, with Table 1's value where the scenario is one of the paper's cases."""
    return case_record(result, paper_mean_error_m=paper_mean_error_m(result.scenario))
