"""ucgr: Unsupervised Contrastive Goal-Reaching in JAX.

Python API::

    import ucgr
    result = ucgr.train(ucgr.Config(env="pointmaze-u", method="ucgr", steps=500_000),
                        progress_fn=lambda step, metrics: print(step, metrics["easy/success"]))
    task = ucgr.envs.make("pointmaze-u", goal="substate")

What the library says goes to the ``ucgr`` logger (``logging.getLogger("ucgr")`` and its children,
one per module, e.g. ``ucgr.training.driver``) at INFO. Where nothing else would show a line (no
handler of yours on the ``ucgr`` loggers, none on the root logger at INFO or below), it is printed
as before: on stdout, warnings and errors on stderr. ``logging.getLogger("ucgr").setLevel(logging.WARNING)``
quiets it; ``logging.basicConfig(level=logging.INFO)`` shows it in your format instead. The root
logger is never configured here.
"""

import logging
import sys

from ucgr import envs
from ucgr.config.checks import from_dict
from ucgr.config.settings import Config
from ucgr.errors import ConfigError


class _Print(logging.Handler):
    """The ``ucgr`` logger's lines printed as ``print`` did, unless another handler would show them."""

    def emit(self, record):
        if getattr(record, "progress", None) is not None or self._shown_elsewhere(record):
            return
        stream = sys.stderr if record.levelno >= logging.WARNING else sys.stdout   # resolved now: capture works
        stream.write(record.getMessage() + "\n")
        stream.flush()

    def _shown_elsewhere(self, record) -> bool:
        logger = logging.getLogger(record.name)
        while logger is not None:
            if logger is logging.root:   # yours, at a level that asks for this record
                return bool(logger.handlers) and logger.level <= record.levelno
            if any(h is not self for h in logger.handlers):
                return True
            if not logger.propagate:
                return False
            logger = logger.parent
        return False


_log = logging.getLogger("ucgr")
_log.setLevel(logging.INFO)
_log.addHandler(_Print())


def train(config: "Config | dict | None" = None, progress_fn=None, **overrides):
    """Train one run (the same as ``ucgr train``) and return its ``RunResult``.

    ``progress_fn(step, metrics)``, as Brax's trainers call theirs, is called on the host after every
    evaluation (between compiled chunks, never inside jit): ``step`` the environment steps per seed so
    far, ``metrics`` that evaluation's numbers as floats, each the mean over the run's seeds
    (``easy/success``, ``hard/success``, ``curriculum/...``, ``wall_time``, ``steps_per_sec``).
    """
    # The driver imports JAX: kept off ``import ucgr`` and the command line's start-up.
    from ucgr.training.driver import run

    if config is None:
        config = Config()
    elif isinstance(config, dict):
        config = from_dict(config)
    if overrides:
        config = config.replace(**overrides)
    return run(config, progress_fn=progress_fn)


def make_train(config: "Config"):
    # The trainer imports JAX: kept off ``import ucgr`` and the command line's start-up.
    from ucgr.training.trainer import make_train as _make_train

    return _make_train(config)


__all__ = ["Config", "ConfigError", "envs", "train", "make_train"]
