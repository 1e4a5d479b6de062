"""Keyword arguments of the Gymnasium envs -> the dicts the Rust core takes."""

from __future__ import annotations

import difflib
from typing import Any, Mapping, Sequence

from . import _core

#: The keywords that `core_configs` takes: the filter's and the env's.
CORE_KEYWORDS = (*_core.FILTER_KEYWORDS, *_core.ENV_KEYWORDS)


def core_configs(**keywords: Any) -> tuple[dict, dict]:
    """The keywords of `gymnasium.make("SafeMerge-v0", ...)` but `scenario` and `render_mode`
    (`_core.FILTER_KEYWORDS` and `_core.ENV_KEYWORDS`; None keeps a default) as the (filter, env)
    dicts that `safemerge.MergeEnv` and `safemerge.BatchEnv` take. Parsed in Rust: an unknown
    keyword or a bad value raises `ValueError` naming the keyword."""
    return _core.configs_from_keywords(keywords)


def check_keywords(keywords: Mapping[str, Any], own: Sequence[str]) -> None:
    """Raises `ValueError` for a keyword that neither the core (`CORE_KEYWORDS`) nor the env
    itself (`own`: its constructor's arguments, such as `scenario` and `render_mode`) takes; the
    message lists every keyword the env accepts, and the nearest one."""
    accepted = (*own, *CORE_KEYWORDS)
    for k in keywords:
        if k not in accepted:
            near = difflib.get_close_matches(k, accepted, n=1)
            hint = f"; did you mean `{near[0]}`?" if near else ""
            raise ValueError(f"unknown keyword `{k}` (expected one of {', '.join(f'`{a}`' for a in accepted)}{hint})")
