"""The flags of a run's settings, one per Config field generated from the dataclass, and the Config
a command builds from them (a configuration file first, every flag typed on top, then validated)."""

from __future__ import annotations

from dataclasses import MISSING, fields

import click

from ucgr.config.checks import from_dict, load_config_file, validate
from ucgr.config.settings import SETTINGS, Config
from ucgr.errors import ConfigError
from ucgr.runs.saved import resume_settings


def _flag_type(f):
    meta = f.metadata
    if meta["choices"]:
        return click.Choice(meta["choices"])
    t = str(f.type)
    if "bool" in t:
        return None
    if "int" in t:
        return click.INT
    if "float" in t:
        return click.FLOAT
    return click.STRING


def config_options(func):
    """Decorate a command with one option per Config field."""
    for f in reversed(fields(Config)):
        if not f.metadata.get("cli", True):
            continue
        name = f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else None
        help_ = f.metadata["help"]
        if _flag_type(f) is None:
            func = click.option(f"--{name}/--no-{name}", f.name, default=default, show_default=True, help=help_)(func)
        else:
            func = click.option(f"--{name}", f.name, type=_flag_type(f), default=default,
                                show_default=default is not None, help=help_)(func)
    return func


def build_config(ctx: click.Context, kwargs: dict, config_file: str | None) -> Config:
    """File settings first, then every flag the user typed on top; then validate."""
    merged = load_config_file(config_file) if config_file else {}
    cfg = from_dict(merged)
    typed = {k: v for k, v in kwargs.items()
             if k in SETTINGS and ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE}
    cfg = cfg.replace(**typed)
    return validate(cfg)


def resume_config(ctx, kwargs, config_file, run_dir, allow_change):
    """The saved configuration of ``run_dir`` with what the user typed now (flags, a config file),
    of which only the settings in ``allow_change`` may differ (``ucgr.runs.saved.resume_settings``)."""
    typed = {k for k in kwargs if ctx.get_parameter_source(k) == click.core.ParameterSource.COMMANDLINE}
    asked = build_config(ctx, kwargs, config_file).to_dict() if (config_file or typed) else None
    if config_file:
        typed |= {k.replace("-", "_") for k in load_config_file(config_file)}
    allowed = {a.strip().replace("-", "_") for a in allow_change.split(",") if a.strip()}
    return resume_settings(run_dir, asked, typed, allowed)


def int_list(text: str, what: str) -> list[int]:
    try:
        vals = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"{what} must be a comma-separated list of integers; got '{text}'") from None
    if not vals or min(vals) < 1:
        raise ConfigError(f"{what} must be positive integers; got '{text}'")
    return vals
