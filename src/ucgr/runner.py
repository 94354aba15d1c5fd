"""Drive a compiled training run: progress, metrics files, pictures, final parameters.

The driver calls the Trainer's pure pieces, vmapped over seeds, chunk by chunk; between chunks it
only updates the progress bar, and after each evaluation it appends one whole row per seed to the
metrics files (flushed and fsynced, so an interrupted run leaves only whole rows behind).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import jax
import numpy as np

from ucgr.config import Config, ConfigError, ratio_text, resolved_summary, validate


@dataclass
class RunResult:
    run_dir: Path
    rows: list = field(default_factory=list)   # one dict per (evaluation, seed)
    wall_time: float = 0.0
    compile_time: float = 0.0
    env_steps: int = 0

    def last(self, key: str, seed: int | None = None):
        rows = [r for r in self.rows if seed is None or r["seed"] == seed]
        return rows[-1][key]


def default_run_dir(cfg: Config) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{stamp}-{cfg.env}-{cfg.method}-s{cfg.seed}"


class MetricsWriter:
    """Appends rows to metrics.csv and metrics.jsonl; each row is written whole and synced."""

    def __init__(self, run_dir: Path):
        self.csv_path = run_dir / "metrics.csv"
        self.jsonl_path = run_dir / "metrics.jsonl"
        self.columns = None

    def read(self) -> list[dict]:
        if not self.jsonl_path.exists():
            return []
        rows = []
        for line in self.jsonl_path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a row cut short by SIGKILL: dropped
                break
        return rows

    def truncate(self, evals: int) -> list[dict]:
        """Keep only rows of evaluations <= evals (those after a checkpoint are redone on resume)."""
        rows = [r for r in self.read() if r["eval"] <= evals]
        for path in (self.csv_path, self.jsonl_path):
            if path.exists():
                path.unlink()
        if rows:
            self.columns = None
            self.write(rows)
        return rows

    def write(self, rows: list[dict]):
        if self.columns is None:
            self.columns = list(rows[0].keys())
            if not self.csv_path.exists():
                self.csv_path.write_text(",".join(self.columns) + "\n")
        csv_text = "".join(",".join(_fmt(r[c]) for c in self.columns) + "\n" for r in rows)
        json_text = "".join(json.dumps(r) + "\n" for r in rows)
        for path, text in ((self.csv_path, csv_text), (self.jsonl_path, json_text)):
            with open(path, "a") as f:
                f.write(text)
                f.flush()
                os.fsync(f.fileno())


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def _chunking(rounds: int, target: int = 10) -> tuple[int, int]:
    """Split an evaluation interval into equal chunks (for the progress bar): (chunks, rounds each)."""
    for q in range(min(target, rounds), 0, -1):
        if rounds % q == 0:
            return q, rounds // q
    return 1, rounds


class NonFiniteError(RuntimeError):
    """A loss, gradient or parameter became NaN or infinite (exit code 3)."""


class Interrupted(RuntimeError):
    """SIGINT or SIGTERM: a checkpoint was written at the next safe point (exit code 130)."""


# Test hook: poison the critic's parameters with NaN before the chunk of this evaluation (1-based).
_POISON_ENV = "UCGR_TEST_POISON_EVAL"


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _state_bytes(carry_shape) -> int:
    """Bytes of the training state (what a checkpoint holds), from its shapes alone."""
    return sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree.leaves(carry_shape))


def _gib(n: int) -> str:
    return f"{n / 2 ** 30:.2f} GiB" if n >= 2 ** 27 else f"{n / 2 ** 20:.1f} MiB"


def _check_disk(cfg: Config, need_one: int, out: Path) -> str:
    """Refuse, before compiling, a run whose checkpoints cannot fit on the run folder's disk: up to
    ``keep_checkpoints`` are kept, plus the one being written. Returns the line the run prints."""
    import shutil

    free = shutil.disk_usage(out).free
    need = need_one * (cfg.keep_checkpoints + 1)
    line = (f"checkpoints: {_gib(need_one)} each, {cfg.keep_checkpoints} kept ({_gib(need)} with the one being "
            f"written); {_gib(free)} free in {out}")
    if free < need:
        raise ConfigError(f"not enough disk for the checkpoints: {line}; lower --keep-checkpoints or "
                          f"--buffer-size, or choose another --run-dir")
    return line


def _check_memory(cfg: Config, need: int, n_seeds: int) -> None:
    """Refuse, before compiling, a run whose training state alone cannot fit in this machine's memory
    (the replay buffer dominates it: buffer_size x (observation + goal) floats per seed)."""
    have = _physical_memory()
    if have and cfg.devices == 1 and need > 0.8 * have:
        per_seed = need / n_seeds / 2 ** 30
        raise ConfigError(
            f"the training state needs {need / 2 ** 30:.1f} GiB ({per_seed:.1f} GiB per seed, mostly the replay "
            f"buffer of {cfg.buffer_size} transitions) but this machine has {have / 2 ** 30:.1f} GiB; "
            f"lower --buffer-size or --num-seeds")


def writable_dir(path, what: str) -> Path:
    """``path`` created if need be and checked writable, or a one-line ConfigError (before compiling)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ucgr-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"cannot write the {what} {out}: {e.strerror or e}") from None
    return out


def run(cfg: Config, seeds: Sequence[int] | None = None, progress: bool = True,
        run_dir: str | os.PathLike | None = None, resume: bool = False) -> RunResult:
    """Train ``seeds`` (default: cfg.seed) of one configuration together, vmapped.

    With ``resume``, continue the run in ``run_dir`` from its last checkpoint.
    """
    import jax.numpy as jnp
    from tqdm.auto import tqdm

    from ucgr import checkpoint as ckpt
    from ucgr.train import make_train

    cfg = validate(cfg)
    seeds = list(seeds) if seeds is not None else [cfg.seed]
    out = writable_dir(run_dir or cfg.run_dir or default_run_dir(cfg), "run directory")
    trainer = make_train(cfg)
    resolved = resolved_summary(trainer.cfg)
    if not resume:
        (out / "config.json").write_text(json.dumps({**cfg.to_dict(), "seeds": seeds, "resolved": resolved},
                                                    indent=2) + "\n")
    place = _placement(cfg, trainer)
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))
    init = jax.jit(trainer.init_seeds)
    # The carry is donated: without that, the old and new training state (mostly the replay buffer)
    # are alive together, twice the memory; a 19x19 FourRooms run with 3 seeds and a 1M buffer was
    # killed for it on a 24 GiB machine.
    chunk = jax.jit(jax.vmap(trainer.run_rounds, in_axes=(0, None, None)), static_argnums=2, donate_argnums=0)
    evaluate = jax.jit(jax.vmap(trainer.evaluate), donate_argnums=0)
    finite = jax.jit(lambda c: {"parameters": jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in
                                                                 jax.tree.leaves((c.learner.critic, c.learner.actor, c.learner.log_alpha))])),
                                **{k: jnp.all(jnp.isfinite(v)) for k, v in c.stats.items()}})
    like = jax.eval_shape(init, keys)   # shapes only: nothing is compiled or allocated
    state_bytes = _state_bytes(like)
    _check_memory(cfg, state_bytes, len(seeds))
    disk_line = _check_disk(cfg, state_bytes, out)
    n_chunks, per_chunk = _chunking(trainer.rounds_per_eval)
    steps_per_chunk = per_chunk * cfg.steps_per_round * len(seeds)
    ckdir = out / "checkpoints"

    writer = MetricsWriter(out)
    result = RunResult(run_dir=out)
    e0, q0 = 0, 0
    if resume:
        carry, e0, q0, found = ckpt.load_latest(ckdir, like)
        carry = place(carry)
        result.rows = writer.truncate(e0)
    t_start = time.perf_counter()
    done_steps = (cfg.prefill_rounds + (e0 * n_chunks + q0) * per_chunk) * cfg.steps_per_round * len(seeds)
    bar = tqdm(total=trainer.total_steps * len(seeds), unit="step", unit_scale=True, dynamic_ncols=True,
               disable=not progress, desc=f"{cfg.env} {cfg.method}", initial=0)
    if not resume:
        carry = jax.block_until_ready(place(init(keys)))
    bar.update(done_steps)
    bar.write(f"{cfg.env} {cfg.method}: {ratio_text(trainer.cfg)}")
    bar.write(disk_line)
    if resume:
        bar.write(f"resumed from {found.name}: evaluation {e0}, chunk {q0}")
    poison = int(os.environ.get(_POISON_ENV, "0"))
    first_update, train_time, trained_steps, sps = None, 0.0, 0, float("nan")
    with ckpt.StopOnSignal() as stop:
        for e in range(e0, cfg.num_evals):
            for q in range(q0 if e == e0 else 0, n_chunks):
                if poison == e + 1 and q == 0:
                    carry = carry._replace(learner=carry.learner._replace(
                        critic=jax.tree.map(lambda x: x * jnp.nan, carry.learner.critic)))
                t0 = time.perf_counter()
                carry = jax.block_until_ready(chunk(carry, e * trainer.rounds_per_eval + q * per_chunk, per_chunk))
                dt = time.perf_counter() - t0
                if first_update is None:
                    first_update = result.compile_time = time.perf_counter() - t_start
                else:
                    train_time += dt
                    trained_steps += steps_per_chunk
                bad = [k for k, ok in jax.device_get(finite(carry)).items() if not np.all(ok)]
                if bad:
                    step = int(np.asarray(carry.env_steps)[0])
                    last = ckpt.latest(ckdir)
                    kept = f"last good checkpoint kept: {last}" if last else "no checkpoint was written yet"
                    bar.close()
                    raise NonFiniteError(f"non-finite {', '.join(bad)} during evaluation interval {e + 1} "
                                         f"(by env step {step:,}); {kept}")
                bar.update(steps_per_chunk)
                if stop.requested:
                    bar.close()
                    path = ckpt.save(ckdir, carry, e, q + 1, cfg.keep_checkpoints)
                    raise Interrupted(f"interrupted; checkpoint {path.name} written. Resume with: "
                                      f"ucgr train --resume {out}")
            carry, metrics, picture = evaluate(carry)
            metrics = jax.device_get(metrics)
            picture = jax.device_get(picture)
            wall = time.perf_counter() - t_start
            steps = int(metrics["env_steps"][0])
            if trained_steps:
                sps = trained_steps / train_time
            rows = []
            for i, s in enumerate(seeds):
                row = {"seed": s, "eval": e + 1, "env_steps": steps, "wall_time": round(wall, 3),
                       "steps_per_sec": round(sps, 1)}
                row.update({k: float(v[i]) for k, v in metrics.items() if k != "env_steps"})
                rows.append(row)
            writer.write(rows)
            result.rows.extend(rows)
            _save_picture(trainer, out, e + 1, jax.tree.map(lambda x: x[0], picture))
            if (e + 1) % cfg.checkpoint_every == 0 or e + 1 == cfg.num_evals:
                ckpt.save(ckdir, carry, e + 1, 0, cfg.keep_checkpoints)
            bar.set_postfix({"sps": f"{sps:,.0f}", "easy": f"{np.mean(metrics['easy/success']):.2f}",
                             "hard": f"{np.mean(metrics['hard/success']):.2f}"}, refresh=True)
    bar.close()
    result.wall_time = time.perf_counter() - t_start
    result.env_steps = int(np.asarray(carry.env_steps)[0])
    _save_params(out / "params.msgpack", carry.learner)
    summary = {"wall_time": result.wall_time, "time_to_first_update": result.compile_time,
               "env_steps": result.env_steps, "steps_per_sec": sps, "seeds": seeds,
               "env_steps_per_update": resolved["env_steps_per_update"],
               "final": {k: v for k, v in result.rows[-1].items() if "/" in k}}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return result


def _placement(cfg: Config, trainer):
    """Shard the carry over ``cfg.devices`` local devices (identity for one device)."""
    from ucgr.config import ConfigError
    from ucgr import parallel

    n = cfg.devices or jax.device_count()
    if n == 1:
        return lambda carry: carry
    if cfg.num_envs % n or cfg.batch_size % n:
        raise ConfigError(f"num_envs ({cfg.num_envs}) and batch_size ({cfg.batch_size}) must be divisible by "
                          f"the {n} devices")
    mesh = parallel.make_mesh(n)
    trainer.constrain_batch = parallel.batch_constraint(mesh)
    return lambda carry: jax.device_put(carry, parallel.carry_shardings(carry, mesh, seed_axis=True))


def _params(learner_state) -> dict:
    """What params.msgpack holds: every seed's networks and temperature."""
    return {"critic": learner_state.critic, "actor": learner_state.actor, "log_alpha": learner_state.log_alpha}


def _save_params(path: Path, learner_state):
    from flax import serialization

    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(serialization.to_bytes(jax.device_get(_params(learner_state))))
    os.replace(tmp, path)


def load_params(path: Path, learner_state):
    """``learner_state`` (shaped like the run's, e.g. a fresh one) with params.msgpack's networks and
    temperature in place of its own."""
    from flax import serialization

    got = serialization.from_bytes(_params(learner_state), Path(path).read_bytes())
    return learner_state._replace(**got)


def _save_picture(trainer, out: Path, index: int, picture):
    if trainer.task.layout is None:
        return
    from ucgr.plots import curriculum_frame

    frames = out / "curriculum"
    frames.mkdir(exist_ok=True)
    curriculum_frame(trainer, picture, frames / f"eval_{index:03d}.png", index)
