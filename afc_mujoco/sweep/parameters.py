"""Every scenario parameter by name, derived from the registered parts, and how a value is written.

The names (see `afc-mujoco sweep --list-parameters`):

| name                      | from |
| ------------------------- | ---- |
| `controller`              | a registered controller's name, or a reference `module:Class` / `file.py:Class` |
| `disturbance`             | `none`, or registered kinds joined by `+` (e.g. `spring+torque`) |
| `timestep_s`, `integrator`, `duration_s` | `SimulationSettings` |
| `payload_mass_kg`         | the simulated arm's payload [kg] (the MJCF's by default) |
| `<controller>.<field>`    | each controller's Parameters dataclass, e.g. `afc.c`, `pd.kd` |
| `<disturbance>.<field>`   | each disturbance's dataclass, e.g. `spring.stiffness_n_per_m`, `torque.torque_nm` |

A part's parameter applies only to scenarios with that part; elsewhere it is None (empty in the
results). Names of earlier versions are accepted (`ALIASES`: `c` is `afc.c`, `pd_kd` is `pd.kd`, …).

Values, on the command line (`NAME=VALUES`) or as a TOML string:

| form                      | meaning |
| ------------------------- | ------- |
| `0.8`                     | one value |
| `0.4,0.8,1.2`             | a list |
| `0.2:1.6:8`               | 8 values evenly spaced from 0.2 to 1.6, both included |
| `0.0005:0.004:4:log`      | 4 values geometrically spaced (start and stop > 0) |
| `10;5`                    | one vector value (`torque.torque_nm`, `spring.anchor_m`); a single number is every component |

Range values are rounded to 12 significant digits, so `0.1:0.3:3` gives 0.1, 0.2, 0.3 and not
0.30000000000000004. In TOML a value may also be a number, a boolean, an array of values (an
inner array is a vector), or an inline table `{ start = 0.2, stop = 1.6, count = 8, spacing =
"linear" }` ("log" for geometric).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from afc_mujoco.arms.arm import DEFAULT_ARM, SHIPPED_ARMS, load_arm
from afc_mujoco.controllers import CONTROLLERS, AFCGains
from afc_mujoco.disturbances import DISTURBANCES
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.limits import check_steps
from afc_mujoco.parameters import ParameterInfo, parameters_of
from afc_mujoco.sensors.settings import PRESETS, USED_ONLY_WITH, ActuatorSettings, SensorSettings
from afc_mujoco.sim.scenario import Scenario, SimulationSettings


class SweepError(AfcMujocoError, ValueError):
    """A sweep specification is invalid: the message names the key and the bad value."""


Value = float | bool | str | tuple[float, ...]
Point = dict[str, Any]  # one scenario's parameters by name; None where one does not apply

SENSOR_RULES = {f"sensors.{name}": rule for name, rule in USED_ONLY_WITH.items()}

# Names of earlier versions -> today's.
ALIASES = {
    "c": "afc.c", "kc": "afc.kc", "afc_kp": "afc.kp", "afc_kd": "afc.kd", "feedforward": "afc.feedforward",
    "inertia_model": "afc.model", "pd_kp": "pd.kp", "pd_kd": "pd.kd", "torque_nm": "torque.torque_nm",
    "harmonic_amplitude_n": "harmonic.amplitude_n", "harmonic_frequency_rad_s": "harmonic.frequency_rad_s",
    "spring_stiffness_n_per_m": "spring.stiffness_n_per_m",
}


@dataclass(frozen=True)
class Parameter:
    """One scenario parameter.

    kind: "float", "int", "bool", "choice", "vector", or "part" (controller, disturbance);
    scope: "all", "controller" or "disturbance"; part: the part it belongs to ("" for all).
    """

    name: str
    kind: str
    default: Any
    scope: str
    part: str
    help: str
    choices: tuple[str, ...] = ()
    info: ParameterInfo | None = None

    @property
    def numeric(self) -> bool:
        """Whether ranges, line plots and heat maps make sense for it."""
        return self.kind in ("float", "int")

    @property
    def applies_text(self) -> str:
        """Where it applies, for tables and errors."""
        if self.name in SENSOR_RULES:
            return f"scenarios with {SENSOR_RULES[self.name].text}"
        if self.scope == "all":
            return "all"
        return f"the {self.part} controller" if self.scope == "controller" else \
            f"scenarios with the {self.part} disturbance"


_cache: dict[tuple[tuple[str, ...], tuple[str, ...]], dict[str, Parameter]] = {}


def parameters() -> dict[str, Parameter]:
    """Every parameter, for the parts registered now (user parts appear once they are loaded)."""
    key = (CONTROLLERS.names(), DISTURBANCES.names())
    if key not in _cache:
        _cache[key] = _table()
    return _cache[key]


def _table() -> dict[str, Parameter]:
    table = [
        Parameter("controller", "part", AFCGains.part, "all", "", "the controller: a registered name or module:Class / "
                  "file.py:Class", CONTROLLERS.names()),
        Parameter("disturbance", "part", "none", "all", "",
                  "disturbances acting together: none, or kinds joined by '+' (e.g. torque+spring)",
                  ("none", *DISTURBANCES.names())),
        *(_of(info, "all", "", info.name) for info in parameters_of(SimulationSettings)),
        Parameter("arm", "part", DEFAULT_ARM, "all", "", "the arm: a shipped arm's name or an MJCF file "
                  "following the conventions (README, 'Bring your own arm')", tuple(SHIPPED_ARMS)),
        Parameter("payload_mass_kg", "float", None, "all", "",
                  "payload at the end point of the simulated arm [kg] (empty: the arm's MJCF's)"),
        Parameter("sensors", "choice", "ideal", "all", "", "a preset of the sensors.* and actuator.* settings; "
                  "those given as well replace the preset's", tuple(PRESETS)),
        *(_of(info, "all", "", f"sensors.{info.name}") for info in parameters_of(SensorSettings)),
        *(_of(info, "all", "", f"actuator.{info.name}") for info in parameters_of(ActuatorSettings)),
    ]
    for cls in CONTROLLERS:
        table += [_of(info, "controller", cls.name, f"{cls.name}.{info.name}") for info in parameters_of(cls.parameters)]
    for kind in DISTURBANCES:
        table += [_of(info, "disturbance", kind.name, f"{kind.name}.{info.name}") for info in parameters_of(kind)]
    return {p.name: p for p in table}


def _of(info: ParameterInfo, scope: str, part: str, name: str) -> Parameter:
    return Parameter(name, info.kind, info.default, scope, part, info.describe(), info.choices, info)


def controller_part(value: str) -> str:
    """The registered name of a `controller` value (a name or a reference, loaded if need be)."""
    return CONTROLLERS.get(value).name


def applies(parameter: Parameter, point: Point) -> bool:
    """Whether a parameter matters to the scenario of this point (a full one: every parameter has a value)."""
    if parameter.name in SENSOR_RULES:  # a sensor setting that acts only with some choice of another
        return SENSOR_RULES[parameter.name].holds({name[len("sensors."):]: value for name, value in point.items()
                                                    if name.startswith("sensors.")})
    if parameter.scope == "all":
        return True
    if parameter.scope == "controller":
        return controller_part(str(point["controller"])) == parameter.part
    return parameter.part in str(point["disturbance"]).split("+")


def normalise(point: Point) -> Point:
    """The point over every parameter, with those that do not apply set to None; vectors as lists (as JSON has them)."""
    full = {name: point.get(name, p.default) for name, p in parameters().items()}
    return {name: (_json_native(full[name]) if applies(p, full) else None) for name, p in parameters().items()}


def _json_native(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def varying(points: Sequence[Point]) -> list[str]:
    """Parameters that take more than one value among the points, in table order."""
    return [name for name in parameters()
            if len({_distinct(p.get(name)) for p in points if p.get(name) is not None}) > 1]


def _distinct(value: Any) -> Any:
    """A hashable key equal only for equal JSON values (1, 1.0 and true are three)."""
    return (type(value), tuple(value) if isinstance(value, list) else value)


def build_scenario(point: Point) -> Scenario:
    """The Scenario of a point (raises AfcMujocoError on a value out of its domain, or on more steps
    than this machine could simulate: `limits.check_steps`)."""
    table = parameters()
    p = {**{n: q.default for n, q in table.items()}, **{k: v for k, v in point.items() if v is not None}}
    simulation = SimulationSettings(**{f.name: p[f.name] for f in dataclasses.fields(SimulationSettings)})
    check_steps(simulation)  # a Scenario counts its steps in integers: 1e300 s at 1e-300 s would overflow
    controller = CONTROLLERS.get(str(p["controller"]))
    gains = controller.parameters(**{f.name: _typed(p[f"{controller.name}.{f.name}"])
                                     for f in dataclasses.fields(controller.parameters)})
    kinds = [] if p["disturbance"] == "none" else str(p["disturbance"]).split("+")
    disturbances = []
    for name in kinds:
        kind = DISTURBANCES.get(name)
        disturbances.append(kind(**{f.name: _typed(p[f"{name}.{f.name}"]) for f in dataclasses.fields(kind)}))
    sensors = SensorSettings(**{f.name: p[f"sensors.{f.name}"] for f in dataclasses.fields(SensorSettings)})
    actuator = ActuatorSettings(**{f.name: p[f"actuator.{f.name}"] for f in dataclasses.fields(ActuatorSettings)})
    return Scenario(controller=gains, disturbances=tuple(disturbances), simulation=simulation,
                    payload_mass_kg=p["payload_mass_kg"], sensors=sensors, actuator=actuator,
                    arm=load_arm(str(p["arm"])))


def expand_preset(point: Point) -> Point:
    """The point with its `sensors` preset's values for every sensors.* / actuator.* it does not set."""
    if "sensors" not in point:
        return point
    sensors, actuator = PRESETS[str(point["sensors"])]
    expanded = dict(point)
    for prefix, settings in (("sensors", sensors), ("actuator", actuator)):
        for name, value in settings.values().items():
            expanded.setdefault(f"{prefix}.{name}", value)
    return expanded


def _typed(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def scenarios_of(points: Sequence[Point]) -> list[Scenario]:
    """Scenarios of the points; a combination out of its domain is a SweepError naming its values."""
    scenarios = []
    table = parameters()
    for point in points:
        try:
            scenarios.append(build_scenario(point))
        except AfcMujocoError as error:
            shown = ", ".join(f"{k}={format_value(v)}" for k, v in point.items()
                              if v is not None and k in table and v != _json_native(table[k].default))
            raise SweepError(f"scenario {shown or 'of defaults'}: {error}") from None
    return scenarios


def parameter_table() -> list[dict[str, str]]:
    """Rows describing every parameter: name, default, applies to, meaning (for --list-parameters)."""
    aliases: dict[str, list[str]] = {}
    for old, new in ALIASES.items():
        aliases.setdefault(new, []).append(old)
    rows = []
    for p in parameters().values():
        choices = f" ({', '.join(p.choices)})" if p.kind == "part" and p.name in ("controller", "arm") else ""
        was = f" (was: {', '.join(aliases[p.name])})" if p.name in aliases else ""
        rows.append({"name": p.name, "default": format_value(p.default), "applies to": p.applies_text,
                     "meaning": p.help + choices + was})
    return rows


def format_value(value: Any) -> str:
    """A value as the results files write it: shortest round-trip float, true/false, a;b for vectors, '' for None."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple | list):
        return ";".join(format_value(float(v)) for v in value)
    return str(value)


# --- values -------------------------------------------------------------------------------------


def _round(value: float) -> float:
    return float(f"{value:.12g}")


def _range(name: str, start: float, stop: float, count: float, spacing: str, text: str) -> list[float]:
    if not (float(count).is_integer() and 1 <= count <= MAX_RANGE_COUNT):
        raise SweepError(f"parameter '{name}': range '{text}' needs a whole count from 1 to {MAX_RANGE_COUNT}, "
                         f"got {int(count) if float(count).is_integer() else count}")
    if spacing == "log":
        if not (start > 0 and stop > 0):
            raise SweepError(f"parameter '{name}': log range '{text}' needs start and stop > 0")
        values = np.geomspace(start, stop, int(count))
    elif spacing == "linear":
        values = np.linspace(start, stop, int(count))
    else:
        raise SweepError(f"parameter '{name}': range spacing must be 'linear' or 'log', got '{spacing}'")
    return [_round(float(v)) for v in values]


MAX_RANGE_COUNT = 100_000


def _number(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepError(f"parameter '{name}': '{text}' is not a number") from None
    if not math.isfinite(value):
        raise SweepError(f"parameter '{name}': '{text}' is not a finite number")
    return value


def parse_text(parameter: Parameter, text: str) -> list[Value]:
    """Values of a command-line or TOML string: a value, a comma list or a range."""
    name, text = parameter.name, text.strip()
    if not text:
        raise SweepError(f"parameter '{name}': no value given")
    if parameter.numeric and ":" in text:
        parts = text.split(":")
        spacing = "linear"
        if len(parts) == 4:
            spacing = parts.pop().strip()
        if len(parts) != 3:
            raise SweepError(f"parameter '{name}': bad range '{text}' (write start:stop:count, e.g. 0.2:1.6:8)")
        start, stop, count = (_number(name, p) for p in parts)
        return list(_range(name, start, stop, count, spacing, text))
    return [scalar(parameter, item.strip()) for item in text.split(",")]


def scalar(parameter: Parameter, value: Any) -> Value:
    """One value of a parameter from a string (command line) or a TOML scalar (or list, for a vector)."""
    name = parameter.name
    if parameter.kind in ("float", "int"):
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise SweepError(f"parameter '{name}': {format_value(value) if isinstance(value, bool) else repr(value)} "
                             "is not a number")
        try:
            number = _number(name, value) if isinstance(value, str) else float(value)
        except OverflowError:  # an integer beyond any float (TOML integers have no size limit)
            digits = int(abs(int(value)).bit_length() * math.log10(2)) + 1  # only an int overflows
            raise SweepError(f"parameter '{name}': an integer of {digits} digits is not a finite number") from None
        if not math.isfinite(number):
            raise SweepError(f"parameter '{name}': {value!r} is not a finite number")
        if parameter.kind == "int":
            if not number.is_integer():
                raise SweepError(f"parameter '{name}': {value!r} is not a whole number")
            return int(number)  # type: ignore[return-value]
        return number
    if parameter.kind == "vector":
        return _vector(parameter, value)
    if parameter.kind == "bool":
        if isinstance(value, bool):
            return value
        words = {"true": True, "yes": True, "on": True, "1": True, "false": False, "no": False, "off": False, "0": False}
        if isinstance(value, str) and value.lower() in words:
            return words[value.lower()]
        raise SweepError(f"parameter '{name}': {value!r} is not true or false")
    if not isinstance(value, str):
        raise SweepError(f"parameter '{name}': {value!r} is not one of {', '.join(parameter.choices)}")
    if name == "disturbance":
        return _disturbance_name(value)
    if name == "arm":
        try:
            load_arm(value)
        except AfcMujocoError as error:
            raise SweepError(f"parameter 'arm': {error}") from None
        return value
    if name == "controller":
        try:
            CONTROLLERS.get(value)
        except AfcMujocoError as error:
            raise SweepError(f"parameter 'controller': {error}") from None
        return value
    if value not in parameter.choices:
        raise SweepError(f"parameter '{name}': '{value}' is not one of {', '.join(parameter.choices)}")
    return value


def _vector(parameter: Parameter, value: Any) -> tuple[float, ...]:
    """A vector: a list of numbers, 'a;b;…', or one number for every component of the default."""
    name = parameter.name
    if isinstance(value, str):
        items: list[Any] = [_number(name, v) for v in value.split(";")]
    elif isinstance(value, list):
        items = list(value)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        items = [value]
    else:
        raise SweepError(f"parameter '{name}': {value!r} is not a vector (write a;b or one number)")
    as_number = dataclasses.replace(parameter, kind="float")
    numbers = [float(scalar(as_number, v)) for v in items]  # type: ignore[arg-type]
    if len(numbers) == 1:
        numbers = numbers * max(len(parameter.default), 1)
    return tuple(numbers)


def _disturbance_name(value: str) -> str:
    kinds = [k.strip() for k in value.split("+")]
    if kinds == ["none"]:
        return "none"
    known = DISTURBANCES.names()
    for kind in kinds:
        if kind not in known:
            raise SweepError(
                f"parameter 'disturbance': '{value}' is not a disturbance "
                f"(use none, {', '.join(known)}, or kinds joined by '+')")
    if len(set(kinds)) != len(kinds):
        raise SweepError(f"parameter 'disturbance': '{value}' names a kind twice")
    return "+".join(sorted(kinds))


def toml_values(parameter: Parameter, value: Any) -> list[Value]:
    """Values of a TOML value: a string (as on the command line), a scalar, an array, or a range table."""
    name = parameter.name
    if isinstance(value, str):
        return parse_text(parameter, value)
    if isinstance(value, list):
        if not value:
            raise SweepError(f"parameter '{name}': empty list")
        if parameter.kind == "vector" and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            return [_vector(parameter, value)]
        values: list[Value] = []
        for item in value:
            values.extend(parse_text(parameter, item) if isinstance(item, str) else [scalar(parameter, item)])
        return values
    if isinstance(value, dict):
        if not parameter.numeric:
            raise SweepError(f"parameter '{name}': a range needs a numeric parameter")
        unknown = set(value) - {"start", "stop", "count", "spacing"}
        if unknown or not {"start", "stop", "count"} <= set(value):
            raise SweepError(f"parameter '{name}': a range table needs start, stop, count (and optionally spacing)"
                             + (f", not {', '.join(sorted(unknown))}" if unknown else ""))
        numbers = [scalar(dataclasses.replace(parameter, kind="float"), value[k]) for k in ("start", "stop", "count")]
        spacing = value.get("spacing", "linear")
        if not isinstance(spacing, str):
            raise SweepError(f"parameter '{name}': range spacing must be 'linear' or 'log', got {spacing!r}")
        return list(_range(name, *numbers, spacing, json.dumps(value)))  # type: ignore[arg-type, call-arg]
    return [scalar(parameter, value)]


def unique(values: Iterable[Value]) -> tuple[Value, ...]:
    """Values in order, each once."""
    return tuple(dict.fromkeys(values))
