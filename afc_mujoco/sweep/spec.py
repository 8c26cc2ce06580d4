"""What a sweep runs: a grid of scenario parameters, from command-line options and/or a TOML file.

Every parameter of a scenario has a name here (`PARAMETERS`). A sweep gives some of them a list
of values; the scenarios are every combination of those lists (the last parameter given varies
fastest), the other parameters keep their defaults. A parameter that does not apply to a
scenario (`c` to PD, `spring_stiffness_n_per_m` without a spring) is left out of that scenario
(shown empty in the results), and combinations that differ only in such parameters are one
scenario. Bad input raises `SweepError`, one line naming the key and the bad value.

Values, on the command line (`--param NAME=VALUES`) or as a TOML string:

| form                      | meaning |
| ------------------------- | ------- |
| `0.8`                     | one value |
| `0.4,0.8,1.2`             | a list |
| `0.2:1.6:8`               | 8 values evenly spaced from 0.2 to 1.6, both included |
| `0.0005:0.004:4:log`      | 4 values geometrically spaced (start and stop > 0) |

Range values are rounded to 12 significant digits, so `0.1:0.3:3` gives 0.1, 0.2, 0.3 and not
0.30000000000000004. In TOML a value may also be a number, a boolean, an array of values, or an
inline table `{ start = 0.2, stop = 1.6, count = 8, spacing = "linear" }` ("log" for geometric).

TOML file schema (every table optional; unknown tables or keys are errors):

    [grid]                      # or [[grid]] several times: the scenarios of each, in order
    controller = ["afc", "pd"]  # any parameter of PARAMETERS, values as above
    c = "0.2:1.6:8"

    [figures]
    heatmap = ["c", "timestep_s"]   # one heat map (or a list of such pairs)
    line = "c"                      # one line plot (or a list of names)

Command-line `--param` options apply to every grid of the file, replacing a key it sets.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from afc_mujoco.controllers.base import INERTIA_MODELS, AFCGains, PDGains
from afc_mujoco.disturbances.base import DISTURBANCE_KINDS, ConstantTorque, Disturbance, HarmonicForce, Spring
from afc_mujoco.arms.model import load_arm_model
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario, ScenarioError, SimulationSettings


class SweepError(ValueError):
    """A sweep specification is invalid: the message names the key and the bad value."""


Value = float | bool | str


@dataclass(frozen=True)
class Parameter:
    """One sweepable scenario parameter.

    kind: "float", "bool" or "choice"; applies_to: "all", a controller ("afc", "pd") or a
    disturbance kind ("torque", "harmonic", "spring") that the parameter only matters for.
    """

    name: str
    kind: str
    default: Value
    applies_to: str
    help: str
    choices: tuple[str, ...] = ()

    @property
    def numeric(self) -> bool:
        return self.kind == "float"


def _disturbance_choices() -> tuple[str, ...]:
    return ("none", *DISTURBANCE_KINDS)


def _default_payload_kg() -> float:
    model = load_arm_model()
    return float(model.body("payload").mass[0])


_AFC, _PD, _SIM = AFCGains(), PDGains(), SimulationSettings()
_TORQUE, _HARMONIC, _SPRING = ConstantTorque(), HarmonicForce(), Spring()

PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    Parameter("controller", "choice", "afc", "all", "controller", ("afc", "pd")),
    Parameter("disturbance", "choice", "none", "all",
              "disturbances acting together: none, or kinds joined by '+' (e.g. torque+spring)",
              _disturbance_choices()),
    Parameter("c", "float", _AFC.c, "afc", "AFC inertia-estimate factor: IN = c·diag(H) [-]"),
    Parameter("kc", "float", _AFC.kc, "afc", "AFC constant Kc [-] (1 = full AFC)"),
    Parameter("afc_kp", "float", _AFC.kp, "afc", "AFC outer-loop position gain Kp [s^-2]"),
    Parameter("afc_kd", "float", _AFC.kd, "afc", "AFC outer-loop velocity gain Kd [s^-1]"),
    Parameter("feedforward", "bool", _AFC.feedforward, "afc", "AFC: add the path's joint acceleration to θ̈ref"),
    Parameter("inertia_model", "choice", _AFC.inertia_model, "afc",
              "whose H the AFC estimate uses: plant (the simulated arm, payload included) or nominal "
              "(the MJCF's arm: a payload change is then a disturbance the controller is not told about)",
              INERTIA_MODELS),
    Parameter("pd_kp", "float", _PD.kp, "pd", "PD position gain Kp [N m/rad]"),
    Parameter("pd_kd", "float", _PD.kd, "pd", "PD velocity gain Kd [N m s/rad]"),
    Parameter("timestep_s", "float", _SIM.timestep_s, "all", "simulation and control step [s]"),
    Parameter("integrator", "choice", _SIM.integrator, "all", "MuJoCo integrator", tuple(INTEGRATORS)),
    Parameter("duration_s", "float", _SIM.duration_s, "all", "simulated time [s]"),
    Parameter("payload_mass_kg", "float", _default_payload_kg(), "all",
              "payload at the end point of the simulated arm [kg] (the MJCF's by default)"),
    Parameter("torque_nm", "float", _TORQUE.torque_nm[0], "torque",
              "constant disturbance torque on each of the two joints [N m]"),
    Parameter("harmonic_amplitude_n", "float", _HARMONIC.amplitude_n, "harmonic",
              "harmonic end-point force amplitude A in A sin(ω t) [N]"),
    Parameter("harmonic_frequency_rad_s", "float", _HARMONIC.frequency_rad_s, "harmonic",
              "harmonic force frequency ω [rad/s]"),
    Parameter("harmonic_direction_deg", "float", 0.0, "harmonic",
              "direction of the harmonic force from the world x axis [deg] (0: the paper's 'horizontal')"),
    Parameter("spring_stiffness_n_per_m", "float", _SPRING.stiffness_n_per_m, "spring",
              "end-point spring stiffness [N/m]"),
    Parameter("spring_anchor_x_m", "float", _SPRING.anchor_m[0], "spring", "spring's fixed point, x [m]"),
    Parameter("spring_anchor_y_m", "float", _SPRING.anchor_m[1], "spring", "spring's fixed point, y [m]"),
)}

Point = dict[str, Value | None]  # one scenario's parameters by name; None where one does not apply


# --- values -------------------------------------------------------------------------------------


def _round(value: float) -> float:
    return float(f"{value:.12g}")


def _range(name: str, start: float, stop: float, count: float, spacing: str, text: str) -> list[float]:
    if not (float(count).is_integer() and count >= 1):
        raise SweepError(f"parameter '{name}': range '{text}' needs a whole count >= 1, got {count:g}")
    if spacing == "log":
        if not (start > 0 and stop > 0):
            raise SweepError(f"parameter '{name}': log range '{text}' needs start and stop > 0")
        values = np.geomspace(start, stop, int(count))
    elif spacing == "linear":
        values = np.linspace(start, stop, int(count))
    else:
        raise SweepError(f"parameter '{name}': range spacing must be 'linear' or 'log', got '{spacing}'")
    return [_round(float(v)) for v in values]


def _number(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SweepError(f"parameter '{name}': '{text}' is not a number") from None
    if not math.isfinite(value):
        raise SweepError(f"parameter '{name}': '{text}' is not a finite number")
    return value


def _parse_text(parameter: Parameter, text: str) -> list[Value]:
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
    return [_scalar(parameter, item.strip()) for item in text.split(",")]


def _scalar(parameter: Parameter, value: Any) -> Value:
    """One value of a parameter from a string (command line) or a TOML scalar."""
    name = parameter.name
    if parameter.kind == "float":
        if isinstance(value, bool) or not isinstance(value, int | float | str):
            raise SweepError(f"parameter '{name}': {value!r} is not a number")
        number = _number(name, value) if isinstance(value, str) else float(value)
        if not math.isfinite(number):
            raise SweepError(f"parameter '{name}': {value!r} is not a finite number")
        return number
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
    if value not in parameter.choices:
        raise SweepError(f"parameter '{name}': '{value}' is not one of {', '.join(parameter.choices)}")
    return value


def _disturbance_name(value: str) -> str:
    kinds = [k.strip() for k in value.split("+")]
    if kinds == ["none"]:
        return "none"
    for kind in kinds:
        if kind not in DISTURBANCE_KINDS:
            raise SweepError(
                f"parameter 'disturbance': '{value}' is not a disturbance "
                f"(use none, {', '.join(DISTURBANCE_KINDS)}, or kinds joined by '+')")
    if len(set(kinds)) != len(kinds):
        raise SweepError(f"parameter 'disturbance': '{value}' names a kind twice")
    return "+".join(sorted(kinds))


def _toml_values(parameter: Parameter, value: Any) -> list[Value]:
    name = parameter.name
    if isinstance(value, str):
        return _parse_text(parameter, value)
    if isinstance(value, list):
        if not value:
            raise SweepError(f"parameter '{name}': empty list")
        values: list[Value] = []
        for item in value:
            values.extend(_parse_text(parameter, item) if isinstance(item, str) else [_scalar(parameter, item)])
        return values
    if isinstance(value, dict):
        if not parameter.numeric:
            raise SweepError(f"parameter '{name}': a range needs a numeric parameter")
        unknown = set(value) - {"start", "stop", "count", "spacing"}
        if unknown or not {"start", "stop", "count"} <= set(value):
            raise SweepError(f"parameter '{name}': a range table needs start, stop, count (and optionally spacing)"
                             + (f", not {', '.join(sorted(unknown))}" if unknown else ""))
        numbers = [_scalar(parameter, value[k]) for k in ("start", "stop", "count")]
        spacing = value.get("spacing", "linear")
        return list(_range(name, *numbers, spacing, json.dumps(value)))  # type: ignore[arg-type]
    return [_scalar(parameter, value)]


def _unique(values: Iterable[Value]) -> tuple[Value, ...]:
    return tuple(dict.fromkeys(values))


# --- the specification --------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """Ordered (parameter name, values) axes; the scenarios are their product.

    shared: names set for every grid at once (command-line options), which need to apply to
    some scenario of the whole sweep rather than of this grid.
    """

    axes: tuple[tuple[str, tuple[Value, ...]], ...]
    shared: frozenset[str] = frozenset()

    def replaced(self, name: str, values: tuple[Value, ...]) -> Grid:
        """This grid with one shared axis set (replaced in place, or added at the end)."""
        axes = [(n, values if n == name else v) for n, v in self.axes]
        if name not in dict(self.axes):
            axes.append((name, values))
        return Grid(tuple(axes), self.shared | {name})


@dataclass(frozen=True)
class FigureSpec:
    """Heat maps (pairs of parameter names) and line plots (one name each) to draw."""

    heatmaps: tuple[tuple[str, str], ...] = ()
    lines: tuple[str, ...] = ()


@dataclass(frozen=True)
class SweepSpec:
    """Grids of scenario parameters (their union, in order) and the figures wanted."""

    grids: tuple[Grid, ...] = field(default_factory=lambda: (Grid(()),))
    figures: FigureSpec = field(default_factory=FigureSpec)

    def points(self) -> list[Point]:
        """Every scenario's parameters, in grid order, without duplicates."""
        seen: dict[str, Point] = {}
        shared_used: set[str] = set()
        for grid in self.grids:
            names = [name for name, _ in grid.axes]
            used: set[str] = set()
            for combination in itertools.product(*(values for _, values in grid.axes)):
                point = {name: parameter.default for name, parameter in PARAMETERS.items()}
                point.update(zip(names, combination, strict=True))
                normalised = normalise(point)
                used.update(n for n in names if normalised[n] is not None)
                seen.setdefault(json.dumps(normalised), normalised)
            shared_used |= used & grid.shared
            for name in names:
                if name not in used and name not in grid.shared:
                    _never_applies(name, "of its grid")
        for name in {n for g in self.grids for n in g.shared} - shared_used:
            _never_applies(name, "of the sweep")
        return list(seen.values())


def _never_applies(name: str, where: str) -> None:
    applies = PARAMETERS[name].applies_to
    raise SweepError(f"parameter '{name}' applies only to {_applies_text(applies)}, and no scenario {where} has it")


def _applies_text(applies_to: str) -> str:
    if applies_to in ("afc", "pd"):
        return f"the {applies_to} controller"
    return f"scenarios with the {applies_to} disturbance"


def applies(parameter: Parameter, point: Point) -> bool:
    """Whether a parameter matters to the scenario of this point."""
    if parameter.applies_to == "all":
        return True
    if parameter.applies_to in ("afc", "pd"):
        return point["controller"] == parameter.applies_to
    return parameter.applies_to in str(point["disturbance"]).split("+")


def normalise(point: Point) -> Point:
    """The point with parameters that do not apply set to None."""
    return {name: (point[name] if applies(p, point) else None) for name, p in PARAMETERS.items()}


def fingerprint(points: Sequence[Point]) -> str:
    """A digest of the scenario list: equal for equal sweeps, whatever the spec's spelling."""
    return hashlib.sha256(json.dumps(points).encode()).hexdigest()[:16]


def varying(points: Sequence[Point]) -> list[str]:
    """Parameters that take more than one value among the points, in table order."""
    return [name for name in PARAMETERS if len({p[name] for p in points if p[name] is not None}) > 1]


def build_scenario(point: Point) -> Scenario:
    """The Scenario of a point (raises ScenarioError on a value out of its domain)."""
    p = {**{n: q.default for n, q in PARAMETERS.items()}, **{k: v for k, v in point.items() if v is not None}}
    simulation = SimulationSettings(timestep_s=p["timestep_s"], integrator=p["integrator"], duration_s=p["duration_s"])
    gains: AFCGains | PDGains
    if p["controller"] == "afc":
        gains = AFCGains(kp=p["afc_kp"], kd=p["afc_kd"], c=p["c"], kc=p["kc"], feedforward=p["feedforward"],
                         inertia_model=p["inertia_model"])
    else:
        gains = PDGains(kp=p["pd_kp"], kd=p["pd_kd"])
    disturbances: list[Disturbance] = []
    kinds = [] if p["disturbance"] == "none" else str(p["disturbance"]).split("+")
    for kind in kinds:
        if kind == "torque":
            disturbances.append(ConstantTorque(torque_nm=(p["torque_nm"], p["torque_nm"])))
        elif kind == "harmonic":
            angle = math.radians(p["harmonic_direction_deg"])
            disturbances.append(HarmonicForce(amplitude_n=p["harmonic_amplitude_n"],
                                              frequency_rad_s=p["harmonic_frequency_rad_s"],
                                              direction=(math.cos(angle), math.sin(angle))))
        else:
            disturbances.append(Spring(stiffness_n_per_m=p["spring_stiffness_n_per_m"],
                                       anchor_m=(p["spring_anchor_x_m"], p["spring_anchor_y_m"])))
    return Scenario(controller=gains, disturbances=tuple(disturbances), simulation=simulation,
                    payload_mass_kg=p["payload_mass_kg"])


def scenarios_of(points: Sequence[Point]) -> list[Scenario]:
    """Scenarios of the points; a combination out of its domain is a SweepError naming its values."""
    scenarios = []
    for point in points:
        try:
            scenarios.append(build_scenario(point))
        except ScenarioError as error:
            shown = ", ".join(f"{k}={v}" for k, v in point.items()
                              if v is not None and v != PARAMETERS[k].default)
            raise SweepError(f"scenario {shown or 'of defaults'}: {error}") from None
    return scenarios


# --- building a specification -------------------------------------------------------------------


def _parameter(name: str, where: str) -> Parameter:
    if name in PARAMETERS:
        return PARAMETERS[name]
    close = difflib.get_close_matches(name, list(PARAMETERS), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(PARAMETERS)})"
    raise SweepError(f"{where}unknown parameter '{name}'{hint}")


def _check_values(parameter: Parameter, values: Sequence[Value]) -> None:
    """Each value on its own must make a valid scenario (defaults elsewhere)."""
    probe: dict[str, Value] = {n: p.default for n, p in PARAMETERS.items()}
    if parameter.applies_to in ("afc", "pd"):
        probe["controller"] = parameter.applies_to
    elif parameter.applies_to != "all":
        probe["disturbance"] = parameter.applies_to
    for value in values:
        if parameter.name in ("timestep_s", "duration_s") and isinstance(value, float) and value > 0:
            other = "duration_s" if parameter.name == "timestep_s" else "timestep_s"
            probe[other] = value  # check the value's own domain, not its pairing with the default
        try:
            build_scenario({**probe, parameter.name: value})
        except ScenarioError as error:
            raise SweepError(f"parameter '{parameter.name}': {value!r} is not allowed: {error}") from None


def parse_param_option(text: str) -> tuple[str, tuple[Value, ...]]:
    """One `--param NAME=VALUES` option: (name, values)."""
    name, sep, values = text.partition("=")
    if not sep:
        raise SweepError(f"--param needs NAME=VALUES (e.g. c=0.2:1.6:8), got '{text}'")
    parameter = _parameter(name.strip(), "--param: ")
    parsed = _unique(_parse_text(parameter, values))
    _check_values(parameter, parsed)
    return parameter.name, parsed


def _figures_from_toml(table: Any, where: str) -> FigureSpec:
    if not isinstance(table, dict):
        raise SweepError(f"{where}[figures] must be a table")
    unknown = set(table) - {"heatmap", "line"}
    if unknown:
        raise SweepError(f"{where}[figures] unknown key '{sorted(unknown)[0]}' (known: heatmap, line)")
    heatmaps: list[tuple[str, str]] = []
    raw = table.get("heatmap", [])
    pairs = [raw] if raw and all(isinstance(x, str) for x in raw) else raw
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(x, str) for x in pair)):
            raise SweepError(f"{where}[figures] heatmap must be a pair of parameter names, got {pair!r}")
        heatmaps.append(tuple(_parameter(x, f"{where}[figures] heatmap: ").name for x in pair))  # type: ignore[arg-type]
    raw_lines = table.get("line", [])
    lines = [raw_lines] if isinstance(raw_lines, str) else raw_lines
    if not isinstance(lines, list) or not all(isinstance(x, str) for x in lines):
        raise SweepError(f"{where}[figures] line must be a parameter name or a list of names, got {raw_lines!r}")
    return FigureSpec(tuple(heatmaps), tuple(_parameter(x, f"{where}[figures] line: ").name for x in lines))


def _grid_from_toml(table: Any, where: str) -> Grid:
    if not isinstance(table, dict):
        raise SweepError(f"{where}[grid] must be a table of parameters")
    axes = []
    for key, raw in table.items():
        parameter = _parameter(key, f"{where}[grid] ")
        try:
            values = _unique(_toml_values(parameter, raw))
            _check_values(parameter, values)
        except SweepError as error:
            raise SweepError(f"{where}[grid] {error}") from None
        axes.append((parameter.name, values))
    return Grid(tuple(axes))


def load_spec_file(path: Path) -> SweepSpec:
    """A sweep specification from a TOML file (schema in the module docstring)."""
    where = f"sweep file '{path}': "
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as error:
        raise SweepError(f"{where}cannot read it: {error.strerror or error}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise SweepError(f"{where}not valid TOML: {error}") from None
    unknown = set(data) - {"grid", "figures"}
    if unknown:
        raise SweepError(f"{where}unknown table or key '{sorted(unknown)[0]}' (known: grid, figures)")
    if "grid" not in data:
        raise SweepError(f"{where}no [grid] table: nothing to sweep")
    raw_grids = data["grid"]
    tables = raw_grids if isinstance(raw_grids, list) else [raw_grids]
    grids = tuple(_grid_from_toml(t, where) for t in tables) or (Grid(()),)
    figures = _figures_from_toml(data["figures"], where) if "figures" in data else FigureSpec()
    return SweepSpec(grids=grids, figures=figures)


def build_spec(
    file: Path | None = None,
    params: Sequence[str] = (),
    *,
    heatmaps: Sequence[str] = (),
    lines: Sequence[str] = (),
    fixed: dict[str, Value] | None = None,
) -> SweepSpec:
    """The sweep of a TOML file (optional) with `--param` options applied to each of its grids.

    heatmaps: "X,Y" pairs and lines: names, added to the file's figures. fixed: single values
    set like a `--param` (for options such as `--inertia-model`).
    """
    spec = load_spec_file(file) if file is not None else SweepSpec()
    grids = list(spec.grids)
    given: set[str] = set()
    options = [parse_param_option(p) for p in params]
    for name, value in (fixed or {}).items():
        parameter = _parameter(name, "")
        _check_values(parameter, (value,))
        options.append((name, (value,)))
    for name, values in options:
        if name in given:
            raise SweepError(f"--param: parameter '{name}' given twice")
        given.add(name)
        grids = [g.replaced(name, values) for g in grids]
    figure_pairs = list(spec.figures.heatmaps)
    for text in heatmaps:
        names = [n.strip() for n in text.split(",")]
        if len(names) != 2:
            raise SweepError(f"--heatmap needs two parameter names X,Y, got '{text}'")
        figure_pairs.append(tuple(_parameter(n, "--heatmap: ").name for n in names))  # type: ignore[arg-type]
    figure_lines = [*spec.figures.lines, *(_parameter(n.strip(), "--line: ").name for n in lines)]
    return SweepSpec(grids=tuple(grids), figures=FigureSpec(tuple(dict.fromkeys(figure_pairs)),
                                                           tuple(dict.fromkeys(figure_lines))))


def parameter_table() -> list[dict[str, str]]:
    """Rows describing every parameter: name, default, applies to, meaning (for --list-parameters)."""
    rows = []
    for p in PARAMETERS.values():
        choices = f" ({', '.join(p.choices)})" if p.choices and p.name != "disturbance" else ""
        rows.append({"name": p.name, "default": format_value(p.default),
                     "applies to": "all" if p.applies_to == "all" else p.applies_to, "meaning": p.help + choices})
    return rows


def format_value(value: Value | None) -> str:
    """A value as the results files write it: shortest round-trip float, true/false, '' for None."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)

