"""The user-error type and its "did you mean" helper: the ground floor every other module may import."""

from __future__ import annotations

import difflib


class ConfigError(ValueError):
    """Bad user input: reported as one line, exit code 2."""


def closest(name: str, options) -> str:
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f" (did you mean '{match[0]}'?)" if match else ""


__all__ = ["ConfigError", "closest"]
