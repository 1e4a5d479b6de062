"""Checks a command runs before it starts work: the optional extras it needs are installed, and
nothing it would write is already there (a user's earlier results are never overwritten without
`--force`). Both raise with one line that says what to do."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Iterable, Union

PathLike = Union[str, Path]


class MissingExtra(ImportError):
    """An optional dependency a command needs is not installed."""


#: What the checks raise: a command reports it in one line and exits with status 2.
PREFLIGHT_ERRORS = (FileExistsError, MissingExtra)


def require_extra(module: str, extra: str, purpose: str) -> None:
    """Raise MissingExtra naming the extra to install when `module` cannot be imported."""
    try:
        importlib.import_module(module)
    except ImportError as e:
        raise MissingExtra(f"{purpose} needs {module.split('.')[0]}, which is not installed: pip install 'safemerge[{extra}]'") from e


def refuse_overwrite(paths: Iterable[PathLike], force: bool = False) -> None:
    """Raise FileExistsError naming the first of `paths` that exists, unless `force`."""
    if force:
        return
    existing = [Path(p) for p in paths if Path(p).exists()]
    if existing:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise FileExistsError(f"{str(existing[0])!r}{more} exists from an earlier run: choose another --out, or pass --force to overwrite")
