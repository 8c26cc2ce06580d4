"""The registries of parts: every controller and every disturbance, by name.

A built-in part registers itself in its own module (`@CONTROLLERS.register`); the package
imports every module of `controllers/` and `disturbances/`, so adding a part is adding a file.
A user's part is found without touching this repository, by a reference:

- `package.module:ClassName` — an importable module;
- `path/to/file.py:ClassName` — a Python file;
- an installed package's entry point in the group `afc_mujoco.controllers` or
  `afc_mujoco.disturbances` (loaded the first time a name is looked up).

The class registers under its own `name`. An unknown name, or a reference that cannot be
loaded, is a `PartError`, never a fallback.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
import importlib.util
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Generic, TypeVar

from afc_mujoco.errors import PartError

T = TypeVar("T")
USER_FILE_MODULE = "afc_mujoco_user_"  # the prefix of a file's module, loaded by reference (`_import_file`)


class Registry(Generic[T]):
    """Name -> part class, for one kind of part ("controller" or "disturbance")."""

    def __init__(self, kind: str, entry_point_group: str, base: Callable[[], type],
                 required: tuple[str, ...] = (), check: Callable[[type[T]], str | None] | None = None) -> None:
        self.kind = kind
        self.entry_point_group = entry_point_group
        self._base = base  # the class every part must subclass (a callable: the base module imports this one)
        self.required = required  # class attributes a part must define (the base declares them, unset)
        self._check = check  # what else is wrong with a part class (a sentence), or None
        self._parts: dict[str, type[T]] = {}
        self._references: dict[str, None] = {}  # loaded references, in order (file paths resolved)
        self._entry_points_loaded = False

    def register(self, cls: type[T]) -> type[T]:
        """Class decorator: add a part under its `name` (a second part with that name is an error)."""
        name = getattr(cls, "name", "")
        if not isinstance(cls, type) or not issubclass(cls, self._base()):
            raise PartError(f"{cls!r} is not a {self.kind} (subclass {self._base().__name__})")
        if not name or not name.replace("_", "").isalnum() or not name[0].isalpha():
            raise PartError(f"{self.kind} {cls.__name__} needs a name of letters, digits and '_', got {name!r}")
        missing = [attribute for attribute in self.required if not hasattr(cls, attribute)]
        if missing:
            raise PartError(f"{self.kind} {cls.__name__} ({_where(cls)}) does not set "
                            + ", ".join(f"'{attribute}'" for attribute in missing)
                            + f" (see {self._base().__name__}'s docstring)")
        known = self._parts.get(name)
        if known is not None and known is not cls:
            if f"{known.__module__}.{known.__qualname__}" != f"{cls.__module__}.{cls.__qualname__}":
                raise PartError(f"two {self.kind}s are named '{name}': {_where(known)} and {_where(cls)}")
        problem = self._check(cls) if self._check is not None else None
        if problem:
            raise PartError(f"{self.kind} {cls.__name__} ({_where(cls)}) {problem}")
        self._parts[name] = cls
        return cls

    def names(self) -> tuple[str, ...]:
        """Registered names, built-in ones first, in registration order."""
        self._load_entry_points()
        return tuple(self._parts)

    def __iter__(self) -> Iterator[type[T]]:
        return iter([self._parts[n] for n in self.names()])

    def get(self, name: str) -> type[T]:
        """The part called name, or loaded from a reference `module:Class` / `file.py:Class`."""
        if ":" in name:
            return self.load(name)
        self._load_entry_points()
        if name in self._parts:
            return self._parts[name]
        close = difflib.get_close_matches(name, list(self._parts), n=1)
        hint = f"did you mean '{close[0]}'?" if close else f"known: {', '.join(self._parts)}"
        raise PartError(f"unknown {self.kind} '{name}' ({hint}, or give module:Class or file.py:Class)")

    def load(self, reference: str) -> type[T]:
        """Import `module:Class` or `path/file.py:Class` and register the class."""
        target, _, attribute = reference.rpartition(":")
        if not target or not attribute:
            raise PartError(f"{self.kind} reference '{reference}' must be module:Class or file.py:Class")
        module = _import_file(target, self.kind) if target.endswith(".py") else _import_module(target, self.kind)
        cls = getattr(module, attribute, None)
        if cls is None:
            raise PartError(f"{self.kind} reference '{reference}': {target} has no '{attribute}'")
        registered = self.register(cls)
        where = str(Path(target).expanduser().resolve()) if target.endswith(".py") else target
        self._references[f"{where}:{attribute}"] = None
        return registered

    def outside_parts(self) -> list[type[T]]:
        """The parts registered from outside this package (a reference, an entry point, a user's script)."""
        return [cls for cls in self._parts.values()
                if not (cls.__module__ == "afc_mujoco" or cls.__module__.startswith("afc_mujoco."))]

    def loaded_references(self) -> tuple[str, ...]:
        """References loaded so far (`module:Class`, or `/resolved/file.py:Class`), in order: what another
        process (e.g. a sweep's worker) loads to know the same parts and unpickle their parameters."""
        return tuple(self._references)

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for entry in importlib.metadata.entry_points(group=self.entry_point_group):
            try:
                self.register(entry.load())
            except Exception as error:  # a broken plugin must not hide the built-in parts
                raise PartError(f"{self.kind} entry point '{entry.name}' ({entry.value}) cannot be loaded: "
                                f"{error}") from None


def _where(cls: type) -> str:
    """module.Class, or file.py:Class for a class of a file loaded by reference (its module is named after the path)."""
    file = getattr(sys.modules.get(cls.__module__), "__file__", None)
    if cls.__module__.startswith(USER_FILE_MODULE) and file:
        return f"{file}:{cls.__qualname__}"
    return f"{cls.__module__}.{cls.__qualname__}"


def _import_module(name: str, kind: str) -> Any:
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise PartError(f"{kind} module '{name}' cannot be imported: {error}") from None


def _import_file(path_text: str, kind: str) -> Any:
    """Import a Python file once, as a module named after its resolved path (picklable in forked workers)."""
    path = Path(path_text).expanduser().resolve()
    if not path.is_file():
        raise PartError(f"{kind} file '{path_text}' does not exist")
    name = USER_FILE_MODULE + "".join(ch if ch.isalnum() else "_" for ch in str(path.with_suffix("")))
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PartError(f"{kind} file '{path_text}' cannot be loaded as Python")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise PartError(f"{kind} file '{path_text}' fails on import: {type(error).__name__}: {error}") from None
    return module
