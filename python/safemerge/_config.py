"""Keyword arguments of the Gymnasium envs -> the dicts the Rust core takes."""

from __future__ import annotations

from typing import Any

from . import _core


def core_configs(**keywords: Any) -> tuple[dict, dict]:
    """The keywords of `gymnasium.make("SafeMerge-v0", ...)` but `scenario` and `render_mode`
    (`_core.FILTER_KEYWORDS` and `_core.ENV_KEYWORDS`; None keeps a default) as the (filter, env)
    dicts that `safemerge.MergeEnv` and `safemerge.BatchEnv` take. Parsed in Rust: an unknown
    keyword or a bad value raises `ValueError` naming the keyword."""
    return _core.configs_from_keywords(keywords)
