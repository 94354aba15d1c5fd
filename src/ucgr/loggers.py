"""Live views of a run beside its metrics files, for the tools people watch runs in.

``--log tensorboard`` writes TensorBoard event files under ``RUN_DIR/tensorboard/seed<N>/`` (one
run per seed, so TensorBoard overlays them): every number of each evaluation row as a scalar over
environment steps, and each curriculum frame as an image. ``tensorboard --logdir runs/`` shows them.
"""

from __future__ import annotations

from pathlib import Path

from ucgr.errors import ConfigError

LOGGERS = ("none", "tensorboard")
# Row fields that are not curves (the rest with a '/' and the throughput are).
_NOT_SCALARS = ("seed", "eval", "env_steps")


def check(kind: str) -> None:
    """A one-line ConfigError, before compiling, where the logger's package is missing."""
    if kind == "tensorboard":
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            raise ConfigError("--log tensorboard needs tensorboardX: pip install -c requirements.lock -e '.[log]'") from None


class TensorBoard:
    def __init__(self, out: Path, seeds):
        from tensorboardX import SummaryWriter

        self.writers = {s: SummaryWriter(str(Path(out) / "tensorboard" / f"seed{s}")) for s in seeds}
        self.first = seeds[0]

    def rows(self, rows):
        for r in rows:
            w, step = self.writers[r["seed"]], int(r["env_steps"])
            for k, v in r.items():
                if k not in _NOT_SCALARS and isinstance(v, (int, float)):
                    w.add_scalar(k, float(v), step)
            w.flush()

    def image(self, tag: str, png: Path, step: int):
        """The frame (drawn from the first seed, like the PNG) under the first seed's run."""
        import numpy as np
        from PIL import Image

        arr = np.asarray(Image.open(png).convert("RGB"))
        w = self.writers[self.first]
        w.add_image(tag, arr, int(step), dataformats="HWC")
        w.flush()

    def close(self):
        for w in self.writers.values():
            w.close()


class _Nothing:
    def rows(self, rows):
        pass

    def image(self, tag, png, step):
        pass

    def close(self):
        pass


def make(kind: str, out: Path, seeds):
    check(kind)
    return TensorBoard(out, list(seeds)) if kind == "tensorboard" else _Nothing()
