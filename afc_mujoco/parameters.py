"""Parameters declared once: a part's frozen dataclass fields, with units, help and bounds.

Every controller and disturbance keeps its parameters in one `@dataclass(frozen=True,
kw_only=True)` subclass of `Parameters`, each field made with `param(...)`. From those fields
alone come the command line's options, the sweep parameters (`<part>.<field>`), the TOML keys,
and the parameters written to results.json; the values are checked when the dataclass is built.

| field type              | kind     | a sweep value is written |
| ----------------------- | -------- | ------------------------ |
| float                   | float    | `0.8`, ranges `0.2:1.6:8` |
| int                     | int      | `3` |
| bool                    | bool     | `true` / `false` |
| str with choices        | choice   | one of the choices |
| tuple[float, ...]       | vector   | one number for every component, or components joined by `;` (`10;5`) |
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar

from afc_mujoco.errors import PartError


def param(default: Any, *, help: str, unit: str = "", low: float | None = None, high: float | None = None,
          low_open: bool = False, choices: tuple[str, ...] = (), length: int | None = None) -> Any:
    """A parameter field: default, help text, unit, bounds (low, or above low if low_open; high), choices.

    length: a vector's number of components (None: any number, at least one).
    """
    meta = {"help": help, "unit": unit, "low": low, "high": high, "low_open": low_open, "choices": choices,
            "length": length}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ParameterInfo:
    """What a part's parameter is: name, kind (see module docstring), default, help, unit, bounds, choices."""

    name: str
    kind: str
    default: Any
    help: str
    unit: str
    low: float | None
    high: float | None
    low_open: bool
    choices: tuple[str, ...]
    length: int | None

    @property
    def numeric(self) -> bool:
        """Whether ranges and heat-map axes make sense for it."""
        return self.kind in ("float", "int")

    def describe(self) -> str:
        """Help text with unit and choices, for --help and --list-parameters."""
        unit = f" [{self.unit}]" if self.unit else ""
        choices = f" ({', '.join(self.choices)})" if self.choices else ""
        return f"{self.help}{unit}{choices}"

    def check(self, value: Any, where: str) -> Any:
        """The value, checked against its kind and bounds; PartError naming `where` otherwise."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise PartError(f"{where} must be true or false, got {value!r}")
            return value
        if self.kind == "choice":
            if value not in self.choices:
                raise PartError(f"{where} must be one of {', '.join(self.choices)}, got {value!r}")
            return value
        if self.kind == "vector":
            if value == () and self.default == ():  # an empty default: the part fills it in for the arm
                return value
            if not isinstance(value, tuple) or not value or (self.length is not None and len(value) != self.length):
                size = f"{self.length} numbers" if self.length else "one or more numbers"
                raise PartError(f"{where} must be {size}, got {value!r}")
            return tuple(self._number(v, where) for v in value)
        return self._number(value, where)

    def _number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise PartError(f"{where} must be a number, got {value!r}")
        if self.kind == "int" and not float(value).is_integer():
            raise PartError(f"{where} must be a whole number, got {value!r}")
        if not math.isfinite(value):
            raise PartError(f"{where} must be finite, got {value}")
        unit = f" {self.unit}" if self.unit and self.unit != "-" else ""  # "-": a pure number
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            bound = "above" if self.low_open else "at least"
            if self.low == 0 and self.low_open:
                raise PartError(f"{where} must be a positive finite number, got {value}")
            raise PartError(f"{where} must be {bound} {self.low:g}{unit}, got {value:g}")
        if self.high is not None and value > self.high:
            raise PartError(f"{where} must be at most {self.high:g}{unit}, got {value:g}")
        return int(value) if self.kind == "int" else float(value)


@dataclass(frozen=True, kw_only=True)
class Parameters:
    """Base of a part's parameters: every field is checked when the dataclass is built.

    `part` is the registered name of the part the parameters belong to (e.g. "afc").
    """

    part: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for info in parameters_of(type(self)):
            value = getattr(self, info.name)
            if info.kind == "vector" and isinstance(value, list):
                value = tuple(value)
            if info.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            object.__setattr__(self, info.name, info.check(value, f"{self.part}.{info.name}"))

    def values(self) -> dict[str, Any]:
        """Field values as plain JSON-ready data (vectors as lists)."""
        return {f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
                for f in dataclasses.fields(self)}


_KINDS = {float: "float", int: "int", bool: "bool", str: "choice"}


@typing.no_type_check
def parameters_of(cls: type) -> tuple[ParameterInfo, ...]:
    """The declared parameters of a Parameters dataclass, in field order."""
    cached = cls.__dict__.get("_parameter_infos")
    if cached is not None:
        return cached
    hints = typing.get_type_hints(cls)
    infos = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "help" not in meta:
            raise TypeError(f"{cls.__name__}.{f.name} is not declared with param(...)")
        hint = hints[f.name]
        kind = "vector" if typing.get_origin(hint) is tuple else _KINDS[hint]
        if kind == "choice" and not meta["choices"]:
            raise TypeError(f"{cls.__name__}.{f.name}: a str parameter needs choices")
        infos.append(ParameterInfo(name=f.name, kind=kind, default=f.default, help=meta["help"], unit=meta["unit"],
                                   low=meta["low"], high=meta["high"], low_open=meta["low_open"],
                                   choices=meta["choices"], length=meta["length"]))
    result = tuple(infos)
    type.__setattr__(cls, "_parameter_infos", result)
    return result
