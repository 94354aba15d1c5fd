"""ucgr: Unsupervised Contrastive Goal-Reaching in JAX.

Python API::

    import ucgr
    result = ucgr.train(ucgr.Config(env="pointmaze-u", method="ucgr", steps=500_000))
    task = ucgr.envs.make("pointmaze-u", goal="substate")
"""

from ucgr import envs
from ucgr.config import Config
from ucgr.errors import ConfigError


def train(config: "Config | dict | None" = None, **overrides):
    """Train one run (the same as ``ucgr train``) and return its ``RunResult``."""
    from ucgr.config import from_dict
    from ucgr.training.driver import run

    if config is None:
        config = Config()
    elif isinstance(config, dict):
        config = from_dict(config)
    if overrides:
        config = config.replace(**overrides)
    return run(config)


def make_train(config: "Config"):
    from ucgr.training.trainer import make_train as _make_train

    return _make_train(config)


__all__ = ["Config", "ConfigError", "envs", "train", "make_train"]
