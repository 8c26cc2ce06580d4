"""The paper's experiment: its four disturbance cases, Table 1 (mean track error [m]), its claims."""

from __future__ import annotations

from dataclasses import dataclass

from afc_mujoco.arms.arm import default_arm
from afc_mujoco.arms.path import CirclePath
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.disturbances import ConstantTorque, Disturbance, HarmonicForce, Spring
from afc_mujoco.sim.scenario import Scenario, SimulationSettings

TABLE_1_MEAN_ERROR_M: dict[tuple[str, str], float] = {
    ("afc", "none"): 0.000298,
    ("afc", "torque"): 0.000262,
    ("afc", "spring"): 0.000886,
    ("afc", "harmonic"): 0.00085,
    ("pd", "none"): 0.001294,
    ("pd", "torque"): 0.008386,
    ("pd", "spring"): 0.003872,
    ("pd", "harmonic"): 0.00574,
}
DISTURBANCE_CASES = ("none", "torque", "spring", "harmonic")
PAPER_DISTURBANCES: dict[str, tuple[Disturbance, ...]] = {
    "none": (),
    "torque": (ConstantTorque(),),
    "spring": (Spring(),),
    "harmonic": (HarmonicForce(),),
}
PAPER_PAYLOAD_KG = 0.1
AFC_MAX_MEAN_ERROR_M = 0.001  # "AFC stays below 1 mm in every case"
PD_OVER_AFC_UNDER_TORQUE = 5.0  # PD "worst under the constant torque": at least this many times AFC


@dataclass(frozen=True)
class Claim:
    """One qualitative claim of the paper and whether a run upholds it (None: not judged, a case it is about
    did not run)."""

    text: str
    holds: bool | None


def check_claims(mean_error_m: dict[tuple[str, str], float | None]) -> list[Claim]:
    """The paper's claims judged on measured mean errors by (controller, case) (None = unstable, which fails
    any claim); a claim about a case missing from mean_error_m is not judged."""
    claims = []
    for case in DISTURBANCE_CASES:
        text = f"AFC mean track error under 1 mm ({case})"
        if ("afc", case) not in mean_error_m:
            claims.append(Claim(text, None))
            continue
        afc = mean_error_m[("afc", case)]
        claims.append(Claim(text, afc is not None and afc < AFC_MAX_MEAN_ERROR_M))
    for case in DISTURBANCE_CASES[1:]:
        factor = PD_OVER_AFC_UNDER_TORQUE if case == "torque" else 1.0
        text = (f"PD at least {factor:g}x worse than AFC ({case})" if factor > 1
                else f"PD worse than AFC ({case})")
        if ("afc", case) not in mean_error_m or ("pd", case) not in mean_error_m:
            claims.append(Claim(text, None))
            continue
        afc, pd = mean_error_m[("afc", case)], mean_error_m[("pd", case)]
        claims.append(Claim(text, afc is not None and (pd is None or pd > factor * afc)))
    return claims


def paper_mean_error_m(scenario: Scenario) -> float | None:
    """Table 1's mean track error [m] for a scenario that is one of the paper's eight cases, else None.

    A case is the paper's when its arm (the two-link file, payload, a horizontal plane), path, disturbance and gains
    are the paper's. What the paper does not fix stays free: c, feed-forward, the controller's
    inertia model, the sensors and the numerics (step, integrator, duration, control rate).
    """
    gains = scenario.controller
    if isinstance(gains, AFCGains):
        paper = AFCGains()
        same_gains = (gains.kp, gains.kd, gains.kc) == (paper.kp, paper.kd, paper.kc)
    else:
        same_gains = gains == PDGains()
    case = scenario.disturbance_name
    horizontal = scenario.simulation.gravity_m_s2 == SimulationSettings().gravity_m_s2  # the paper's plane
    paper_arm = (scenario.arm == default_arm() and scenario.payload_kg == PAPER_PAYLOAD_KG
                 and scenario.path == CirclePath() and horizontal)
    if not (same_gains and paper_arm and case in PAPER_DISTURBANCES):
        return None
    if tuple(d.for_arm(scenario.arm.n_joints, CirclePath()) for d in PAPER_DISTURBANCES[case]) != scenario.disturbances:
        return None
    return TABLE_1_MEAN_ERROR_M[(scenario.controller_name, case)]
