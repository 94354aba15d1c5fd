"""Drive a compiled training run: progress, metrics files, pictures, final parameters.
Over 350 lines on purpose: one driver whose steps (checks, compile, chunks, evaluations, faults) read in order.

The driver calls the Trainer's pure pieces, vmapped over seeds, chunk by chunk; between chunks it
only updates the progress bar, and after each evaluation it appends one whole row per seed to the
metrics files (flushed and fsynced, so an interrupted run leaves only whole rows behind).

Exit codes of ``ucgr train`` (see docs/reliability.md): 2 bad input (ConfigError), 3 a non-finite
value (NonFiniteError), 4 a full disk mid-run (DiskFull), 130 interrupted (Interrupted).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno as _errno
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import jax
import numpy as np

from ucgr.config import Config, ratio_text, resolved_summary, validate
from ucgr.errors import ConfigError, DiskFull, Interrupted, NonFiniteError
from ucgr.rundir import MetricsWriter, _fmt, changed_settings, write_config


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


def _chunk_bounds(rounds: int, target: int = 10) -> list[int]:
    """Round offsets that split an evaluation interval into ``min(target, rounds)`` near-equal chunks,
    from 0 to ``rounds``: the progress bar, the stop check and a mid-interval checkpoint come at each.
    The round count is traced, so chunks of unequal length run one compiled program (an interval of
    a prime number of rounds is not one long chunk)."""
    n = max(1, min(target, rounds))
    return [q * rounds // n for q in range(n + 1)]


_NO_SPACE = (_errno.ENOSPC, _errno.EDQUOT)


def _free(folder: Path) -> int | None:
    import shutil

    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _disk_full(what: str, folder: Path, need: int | None, out: Path, ckdir: Path, rows: int) -> DiskFull:
    """The one-line DiskFull of a failed write of ``what`` (``need`` bytes, if known) into ``folder``."""
    from ucgr import checkpoint as ckpt

    free = _free(folder)
    needs = f"needs {need:,} bytes ({_human(need)})" if need is not None else "needs more space"
    has = f", {free:,} bytes free" if free is not None else ""
    last = ckpt.latest(ckdir)
    kept = (f"kept the last good checkpoint {last.name} and {rows} evaluation(s) of metrics rows; free space, then "
            f"resume with: ucgr train --resume {out}") if last else (
            f"kept {rows} evaluation(s) of metrics rows, no checkpoint was written yet; free space, then start the "
            f"run again after removing {out}")
    return DiskFull(f"disk full: writing {what} {needs} in {folder}{has}; {kept}")


@contextlib.contextmanager
def _no_space(what: str, folder: Path, need: int | None, out: Path, ckdir: Path, rows):
    """Turn a write's ENOSPC/EDQUOT into DiskFull (``rows``: a callable, evaluations with metrics rows)."""
    from ucgr import checkpoint as ckpt

    try:
        yield
    except OSError as e:
        if e.errno not in _NO_SPACE:
            raise
        if isinstance(e, ckpt.WriteError):
            folder, need = e.folder, e.need
        raise _disk_full(what, folder, need, out, ckdir, rows()) from None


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


def _human(n: int) -> str:
    return f"{n / 2 ** 10:.1f} KiB" if n < 2 ** 20 else _gib(n)


def _check_disk(cfg: Config, need_one: int, out: Path) -> str:
    """Refuse, before compiling, a run whose checkpoints cannot fit on the run folder's disk: up to
    ``keep_checkpoints`` are kept, plus the one being written (``need_one``: a checkpoint's size at
    most, see ``checkpoint.size_bound``). Returns the line the run prints."""
    import shutil

    free = shutil.disk_usage(out).free
    need = need_one * (cfg.keep_checkpoints + 1)
    line = (f"checkpoints: up to {_gib(need_one)} each, {cfg.keep_checkpoints} kept ({_gib(need)} with the one "
            f"being written); {_gib(free)} free in {out}")
    if free < need:
        raise ConfigError(f"not enough disk for the checkpoints: {line}; lower --keep-checkpoints or "
                          f"--buffer-size, or choose another --run-dir")
    return line


def _check_position(carry, name: str, rounds: int, steps_per_round: int) -> None:
    """A checkpoint's environment steps match the round its name says (a release that split the
    evaluation interval into other chunks would resume from the wrong round)."""
    steps = np.asarray(jax.device_get(carry.env_steps)).ravel()
    if not np.all(steps == rounds * steps_per_round):
        raise ConfigError(f"checkpoint {name} holds {int(steps[0]):,} environment steps per seed, not the "
                          f"{rounds * steps_per_round:,} its chunk number means here (written by a release that "
                          f"split evaluation intervals differently); remove it to resume from the one before")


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

    With ``resume``, continue the run in ``run_dir`` from its last checkpoint. SIGINT or SIGTERM
    (from the start: compiling included) stops the run at the next chunk boundary, writes a checkpoint
    there and raises Interrupted; a second one stops it at once (KeyboardInterrupt, no checkpoint). A
    full disk raises DiskFull.
    """
    from ucgr import checkpoint as ckpt

    # The signals only set a flag, checked at safe points: an exception raised by a signal handler can
    # land anywhere, even in a garbage-collection callback of JAX's, which swallows it.
    with ckpt.StopOnSignal() as stop:
        return _run(cfg, seeds, progress, run_dir, resume, stop)


def _run(cfg, seeds, progress, run_dir, resume, stop) -> RunResult:
    import jax.numpy as jnp
    from tqdm.auto import tqdm

    from ucgr import checkpoint as ckpt
    from ucgr.loop import make_train

    cfg = validate(cfg)
    seeds = list(seeds) if seeds is not None else [cfg.seed]
    out = writable_dir(run_dir or cfg.run_dir or default_run_dir(cfg), "run directory")
    ckdir = out / "checkpoints"
    writer = MetricsWriter(out)
    if not resume and (writer.jsonl_path.exists() or ckpt.latest(ckdir)):
        # A new run here would mix its rows with the earlier run's, and --resume could pick up the
        # earlier run's checkpoint.
        raise ConfigError(f"the run directory {out} holds an earlier run (metrics rows or checkpoints); continue it "
                          f"with ucgr train --resume {out}, or choose another --run-dir")
    from ucgr import loggers

    loggers.check(cfg.log)
    trainer = make_train(cfg)
    resolved = resolved_summary(trainer.cfg)
    done_evals = lambda: len({r["eval"] for r in writer.read()})
    changed = changed_settings(out, cfg) if resume else None
    if not resume or changed:
        # On a resume with --allow-change, config.json says what the run goes on with (resumes.jsonl what changed).
        with _no_space("config.json", out, None, out, ckdir, done_evals):
            write_config(out, cfg, seeds, resolved)
    place = _placement(cfg, trainer)
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))
    fresh = jax.jit(jax.vmap(trainer.fresh))
    # The carry is donated: without that, the old and new training state (mostly the replay buffer)
    # are alive together, twice the memory; a 19x19 FourRooms run with 3 seeds and a 1M buffer was
    # killed for it on a 24 GiB machine. The round count and ``learning`` are traced, so the random
    # prefill runs through this same program: the environment step is compiled once before the first
    # update, not twice (antmaze-u: about half the time to the first update).
    chunk = jax.jit(jax.vmap(trainer.run_rounds, in_axes=(0, None, None, None)), donate_argnums=0)
    after_prefill = jax.jit(jax.vmap(trainer.after_prefill), donate_argnums=0)

    def init(keys):
        carry = chunk(place(fresh(keys)), 0, cfg.prefill_rounds, False)
        return after_prefill(carry)

    evaluate = jax.jit(jax.vmap(trainer.evaluate), donate_argnums=0)
    finite = jax.jit(lambda c: {"parameters": jnp.all(jnp.array([jnp.all(jnp.isfinite(x)) for x in
                                                                 jax.tree.leaves((c.learner.critic, c.learner.actor, c.learner.log_alpha))])),
                                **{k: jnp.all(jnp.isfinite(v)) for k, v in c.stats.items()}})
    like = jax.eval_shape(fresh, keys)   # shapes only: nothing is compiled or allocated
    state_bytes = _state_bytes(like)
    _check_memory(cfg, state_bytes, len(seeds))
    # The buffer holds at most the run's own transitions: a short run's checkpoints stay small.
    filled = (cfg.prefill_rounds + trainer.total_rounds) * cfg.unroll_length
    disk_line = _check_disk(cfg, ckpt.size_bound(like, filled), out)
    bounds = _chunk_bounds(trainer.rounds_per_eval)
    n_chunks = len(bounds) - 1

    result = RunResult(run_dir=out)
    e0, q0 = 0, 0
    if resume:
        carry, e0, q0, found = ckpt.load_latest(ckdir, like)
        ckpt.remove_partial(ckdir)
        carry = place(carry)
        _check_position(carry, found.name, cfg.prefill_rounds + e0 * trainer.rounds_per_eval + bounds[q0],
                        cfg.steps_per_round)
        with _no_space("the metrics files", out, None, out, ckdir, done_evals):
            result.rows = writer.truncate(e0)
            with open(out / "resumes.jsonl", "a") as f:
                f.write(json.dumps({"checkpoint": found.name, "eval": e0, "chunk": q0, "changed": changed or {},
                                    "time": _dt.datetime.now().isoformat(timespec="seconds")}) + "\n")
    t_start = time.perf_counter()
    done_steps = (cfg.prefill_rounds + e0 * trainer.rounds_per_eval + bounds[q0]) * cfg.steps_per_round * len(seeds)
    bar = tqdm(total=trainer.total_steps * len(seeds), unit="step", unit_scale=True, dynamic_ncols=True,
               disable=not progress, desc=f"{cfg.env} {cfg.method}", initial=done_steps)
    # steps done before this start count as initial, not as progress: the rate stays true on a resume
    if not resume:
        carry = jax.block_until_ready(init(keys))
    if stop.requested:   # before the first chunk: nothing trained since the start or the checkpoint
        bar.close()
        raise Interrupted(f"interrupted before training resumed; {found.name} is unchanged. Resume with: ucgr "
                          f"train --resume {out}" if resume else
                          "interrupted before training started: nothing to save; run the same command again")
    bar.write(f"{cfg.env} {cfg.method}: {ratio_text(trainer.cfg)}")
    bar.write(disk_line)
    if resume:
        bar.write(f"resumed from {found.name}: evaluation {e0}, chunk {q0}")
    first_update, train_time, trained_steps, sps = None, 0.0, 0, float("nan")
    live = loggers.make(cfg.log, out, seeds)
    for e in range(e0, cfg.num_evals):
        for q in range(q0 if e == e0 else 0, n_chunks):
            t0 = time.perf_counter()
            n_rounds = bounds[q + 1] - bounds[q]
            steps_per_chunk = n_rounds * cfg.steps_per_round * len(seeds)
            carry = jax.block_until_ready(chunk(carry, e * trainer.rounds_per_eval + bounds[q], n_rounds, True))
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
            if stop.at_once:   # a second signal whose KeyboardInterrupt was lost (raised in a callback)
                bar.close()
                raise KeyboardInterrupt
            if stop.requested:
                bar.close()
                with _no_space("the checkpoint at the stop", ckdir, None, out, ckdir, done_evals):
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
        need = sum(len(t.encode()) for _, t in writer.texts(rows))
        with _no_space(f"the metrics rows of evaluation {e + 1}", out, need, out, ckdir, done_evals):
            writer.write(rows)
        result.rows.extend(rows)
        live.rows(rows)
        with _no_space(f"the curriculum frame of evaluation {e + 1}", out / "curriculum", None, out, ckdir,
                       done_evals):
            frame = _save_picture(trainer, out, e + 1, jax.tree.map(lambda x: x[0], picture))
        if frame is not None:
            live.image("curriculum", frame, steps)
        if (e + 1) % cfg.checkpoint_every == 0 or e + 1 == cfg.num_evals:
            with _no_space(f"checkpoint {ckpt._name(e + 1, 0)}", ckdir, None, out, ckdir, done_evals):
                ckpt.save(ckdir, carry, e + 1, 0, cfg.keep_checkpoints)
        bar.set_postfix({"sps": f"{sps:,.0f}", "easy": f"{np.mean(metrics['easy/success']):.2f}",
                         "hard": f"{np.mean(metrics['hard/success']):.2f}"}, refresh=True)
    bar.close()
    live.close()
    result.wall_time = time.perf_counter() - t_start
    result.env_steps = int(np.asarray(carry.env_steps)[0])
    with _no_space("params.msgpack", out, None, out, ckdir, done_evals):
        _save_params(out / "params.msgpack", carry.learner)
    summary = {"wall_time": result.wall_time, "time_to_first_update": result.compile_time,
               "env_steps": result.env_steps, "steps_per_sec": sps, "seeds": seeds,
               "env_steps_per_update": resolved["env_steps_per_update"],
               "final": {k: v for k, v in result.rows[-1].items() if "/" in k},
               "eval_goal_first_found": _first_found(trainer, carry, seeds)}
    with _no_space("summary.json", out, None, out, ckdir, done_evals):
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return result


def _first_found(trainer, carry, seeds) -> dict:
    """Per evaluation set and seed, the env step at which each of its goals was first achieved in
    training (None: never), from the carry's record."""
    found = np.asarray(jax.device_get(carry.first_found))
    return {name: {str(s): [int(v) if v >= 0 else None for v in found[i, sl]] for i, s in enumerate(seeds)}
            for name, sl in trainer.found_slices.items()}




def _placement(cfg: Config, trainer):
    """Shard the carry over ``cfg.devices`` local devices (identity for one device)."""
    from ucgr.errors import ConfigError
    from ucgr import parallel

    n = cfg.devices or jax.device_count()
    if n == 1:
        return lambda carry: carry
    if cfg.n_envs % n or cfg.batch_size % n:
        raise ConfigError(f"num_envs ({cfg.n_envs}) and batch_size ({cfg.batch_size}) must be divisible by "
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
    try:
        tmp.write_bytes(serialization.to_bytes(jax.device_get(_params(learner_state))))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def load_params(path: Path, learner_state):
    """``learner_state`` (shaped like the run's, e.g. a fresh one) with params.msgpack's networks and
    temperature in place of its own."""
    from flax import serialization

    got = serialization.from_bytes(_params(learner_state), Path(path).read_bytes())
    return learner_state._replace(**got)


def _save_picture(trainer, out: Path, index: int, picture):
    """The curriculum frame of evaluation ``index`` (its path; None for a task without a layout)."""
    if trainer.task.layout is None:
        return None
    from ucgr.frames import curriculum_frame

    frames = out / "curriculum"
    frames.mkdir(exist_ok=True)
    path = frames / f"eval_{index:03d}.png"
    curriculum_frame(trainer, picture, path, index)
    return path
