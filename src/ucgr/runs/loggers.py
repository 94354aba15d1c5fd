"""Live views of a run beside its metrics files, for the tools people watch runs in.

``--log tensorboard`` writes TensorBoard event files under ``RUN_DIR/tensorboard/seed<N>/`` (one
run per seed, so TensorBoard overlays them): every number of each evaluation row as a scalar over
environment steps, and each curriculum frame as an image. ``tensorboard --logdir runs/`` shows them.

``--log wandb`` logs the same to Weights & Biases: one run per seed, project ``ucgr`` (or
``$WANDB_PROJECT``), group = the sweep (a cell's parent folder) or the run folder, config =
``config.json``. Offline by default, under ``RUN_DIR/wandb/`` (``wandb sync`` uploads it later), since
training machines are often off the network; ``WANDB_MODE=online`` logs live.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from importlib.util import find_spec

from ucgr.config.settings import LOGGERS  # noqa: F401  (the choices, with the other settings)
from ucgr.errors import ConfigError

_PACKAGE = {"tensorboard": "tensorboardX", "wandb": "wandb"}
# Row fields that are not curves (the rest with a '/' and the throughput are).
_NOT_SCALARS = ("seed", "eval", "env_steps")


def check(kind: str) -> None:
    """A one-line ConfigError, before compiling, where the logger's package is missing."""
    if kind in _PACKAGE:
        if find_spec(_PACKAGE[kind]) is None:
            raise ConfigError(f"--log {kind} needs {_PACKAGE[kind]}: pip install -c requirements.lock -e '.[log]'")


def _scalars(row):
    return {k: float(v) for k, v in row.items() if k not in _NOT_SCALARS and isinstance(v, (int, float))}


def _frame(png: Path):
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB"))


class TensorBoard:
    def __init__(self, out: Path, seeds):
        from tensorboardX import SummaryWriter

        self.writers = {s: SummaryWriter(str(Path(out) / "tensorboard" / f"seed{s}")) for s in seeds}
        self.first = seeds[0]

    def rows(self, rows):
        for r in rows:
            w, step = self.writers[r["seed"]], int(r["env_steps"])
            for k, v in _scalars(r).items():
                w.add_scalar(k, v, step)
            w.flush()

    def image(self, tag: str, png: Path, step: int):
        """The frame (drawn from the first seed, like the PNG) under the first seed's run."""
        w = self.writers[self.first]
        w.add_image(tag, _frame(png), int(step), dataformats="HWC")
        w.flush()

    def close(self):
        for w in self.writers.values():
            w.close()


class WandB:
    def __init__(self, out: Path, seeds):
        import wandb

        out = Path(out).resolve()
        in_sweep = (out.parent / "sweep.json").is_file()
        config = json.loads((out / "config.json").read_text())
        os.environ.setdefault("WANDB_MODE", "offline")
        os.environ.setdefault("WANDB_SILENT", "true")
        self.wandb, self.first = wandb, seeds[0]
        # One run per seed, all open at once; a resumed run continues the same ids (from the folder's path).
        tag = hashlib.sha1(str(out).encode()).hexdigest()[:12]
        self.runs = {s: wandb.init(project=os.environ.get("WANDB_PROJECT", "ucgr"), dir=str(out),
                                   group=out.parent.name if in_sweep else out.name, name=f"{out.name}-seed{s}",
                                   id=f"{tag}-seed{s}", resume="allow",
                                   config={**config, "seed": s}, reinit="create_new") for s in seeds}

    def rows(self, rows):
        for r in rows:
            self.runs[r["seed"]].log(_scalars(r), step=int(r["env_steps"]))

    def image(self, tag: str, png: Path, step: int):
        self.runs[self.first].log({tag: self.wandb.Image(_frame(png))}, step=int(step))

    def close(self):
        for r in self.runs.values():
            r.finish()


class _Nothing:
    def rows(self, rows):
        pass

    def image(self, tag, png, step):
        pass

    def close(self):
        pass


def make(kind: str, out: Path, seeds):
    check(kind)
    return {"tensorboard": TensorBoard, "wandb": WandB}.get(kind, lambda o, s: _Nothing())(out, list(seeds))
