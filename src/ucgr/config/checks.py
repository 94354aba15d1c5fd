"""Validation: every setting against its range, then the settings against each other and the task,
before any JAX compilation happens, so bad input costs the user nothing; and reading settings from
a mapping or a configuration file.
"""

from __future__ import annotations

import json
import weakref
from dataclasses import fields
from pathlib import Path
from typing import Any

from ucgr.config.settings import SETTINGS, Config
from ucgr.envs import registry as _tasks
from ucgr.envs.spec import TaskOptions
from ucgr.errors import ConfigError, closest

# Configs that validate returned: each is checked once per run and the result passed down (a value
# equal to one returned is that result).
_VALIDATED: weakref.WeakSet = weakref.WeakSet()


def validated(cfg: Config) -> Config:
    """``cfg`` validated: as it is where ``validate`` returned it already, else through ``validate``."""
    return cfg if cfg in _VALIDATED else validate(cfg)


def from_dict(d: dict) -> Config:
    """Build a Config from a mapping (a config file or keyword arguments); reject unknown keys."""
    kw = {}
    for k, v in d.items():
        key = k.replace("-", "_")
        if key not in SETTINGS:
            raise ConfigError(f"unknown setting '{k}'{closest(key, SETTINGS)}")
        kw[key] = _coerce(key, v)
    return Config(**kw)


def _coerce(key: str, v: Any) -> Any:
    f = SETTINGS[key]
    typ = f.type if isinstance(f.type, str) else str(f.type)
    if v is None:
        return None
    try:
        if typ.startswith("bool"):
            if isinstance(v, str):
                if v.lower() in ("1", "true", "yes", "on"):
                    return True
                if v.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError
            return bool(v)
        if "int" in typ:
            if isinstance(v, float) and not v.is_integer():
                raise ValueError
            if isinstance(v, bool):
                raise ValueError
            return int(v)
        if "float" in typ:
            if isinstance(v, bool):
                raise ValueError
            return float(v)
        return str(v)
    except (TypeError, ValueError):
        kind = typ.replace("Optional[", "").rstrip("]")
        raise ConfigError(f"setting '{key}' must be {kind}, got {v!r}") from None


def validate(cfg: Config) -> Config:
    """Check every setting against its range, then the settings against each other and the task.

    Raises ConfigError with a one-line message. Runs before anything is compiled.
    """
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        m = f.metadata
        if v is None:
            continue
        if m["choices"] is not None and v not in m["choices"]:
            raise ConfigError(f"{f.name} must be one of {', '.join(m['choices'])}; got '{v}'")
        lo, hi = m["lo"], m["hi"]
        if lo is not None and (v <= lo if m["lo_open"] else v < lo):
            rel = ">" if m["lo_open"] else ">="
            raise ConfigError(f"{f.name} must be {rel} {lo}; got {v}")
        if hi is not None and v > hi:
            raise ConfigError(f"{f.name} must be <= {hi}; got {v}")
    if cfg.gamma is not None and cfg.gamma >= 1.0:
        raise ConfigError(f"gamma must be < 1; got {cfg.gamma}")
    if cfg.batch_size > cfg.buffer_size:
        raise ConfigError(f"batch_size ({cfg.batch_size}) is larger than buffer_size ({cfg.buffer_size})")
    if cfg.buffer_size < 2 * cfg.steps_per_round:
        raise ConfigError(
            f"buffer_size ({cfg.buffer_size}) must hold at least two rounds of "
            f"num_envs*unroll_length = {2 * cfg.steps_per_round} transitions")
    if cfg.prefill_steps < cfg.batch_size:
        raise ConfigError(f"prefill_steps ({cfg.prefill_steps}) must be at least batch_size ({cfg.batch_size})")
    need = cfg.prefill_steps + cfg.steps_per_round * cfg.num_evals
    if cfg.steps < need:
        raise ConfigError(
            f"steps ({cfg.steps}) too few for {cfg.num_evals} evaluations: need at least prefill_steps + "
            f"num_evals*num_envs*unroll_length = {need}")
    if cfg.ucgr_candidates == "batch" and cfg.ucgr_subset is not None and cfg.ucgr_subset > cfg.batch_size:
        raise ConfigError(f"ucgr_subset ({cfg.ucgr_subset}) is larger than the candidate batch ({cfg.batch_size})")
    if cfg.devices > 1 and (cfg.n_envs % cfg.devices or cfg.batch_size % cfg.devices):
        raise ConfigError(f"num_envs ({cfg.n_envs}) and batch_size ({cfg.batch_size}) must be divisible by "
                          f"devices ({cfg.devices})")
    if cfg.mega_q_cutoff is not None and int(cfg.mega_q_cutoff * cfg.mega_candidates) >= cfg.mega_candidates:
        raise ConfigError(f"mega_q_cutoff ({cfg.mega_q_cutoff}) would drop all {cfg.mega_candidates} candidates")
    # The task itself (name, goal space, maze file) is checked by the registry, also without compiling.
    _tasks.check(cfg.env, cfg.goal, TaskOptions.of(cfg), cfg.sa_encoder, cfg.eval_policy)
    _VALIDATED.add(cfg)
    return cfg


def load_config_file(path: str) -> dict:
    """The settings of a TOML, YAML or JSON file (a mapping), or a one-line ConfigError."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file not found: {path}")
    text = p.read_text()
    try:
        if p.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        elif p.suffix in (".yaml", ".yml"):
            import yaml

            data = yaml.safe_load(text) or {}
        elif p.suffix == ".json":
            data = json.loads(text)
        else:
            raise ConfigError(f"config file must be .toml, .yaml, .yml or .json: {path}")
    except ConfigError:
        raise
    except Exception as e:  # a parse error of any of the three formats
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(f"cannot parse {path}: {msg}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path} must hold a mapping of settings")
    return data
