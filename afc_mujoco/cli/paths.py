"""Paths given on the command line."""

from __future__ import annotations

from pathlib import Path

import typer


def folder(value: str | Path) -> Path:
    """An output folder's path (a string typed, or the option's default); an empty string is refused (as a
    Path it would be '.', the current folder)."""
    if isinstance(value, str) and not value.strip():
        raise typer.BadParameter("an empty path: give a folder")
    return Path(value)
