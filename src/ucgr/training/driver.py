"""Drive a compiled training run: checks, chunks, evaluations, progress and faults. Every file the run
writes is its ``RunFolder``'s (``ucgr.runs.folder``); the compiled pieces are the Trainer's.

The driver calls the Trainer's pure pieces, vmapped over seeds, chunk by chunk; between chunks it
only updates the progress bar, and after each evaluation it appends one whole row per seed to the
metrics files (flushed and fsynced, so an interrupted run leaves only whole rows behind).

Exit codes of ``ucgr train`` (see docs/reliability.md): 2 bad input (ConfigError), 3 a non-finite
value (NonFiniteError), 4 a full disk mid-run (DiskFull), 130 interrupted (Interrupted).
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import jax
import numpy as np

from ucgr.training import chunks as drive
from ucgr.config import Config, ratio_text, validated
from ucgr.errors import Interrupted
from ucgr.runs.folder import RunFolder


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


def run(cfg: Config, seeds: Sequence[int] | None = None, progress: bool = True,
        run_dir: str | os.PathLike | None = None, resume: bool = False) -> RunResult:
    """Train ``seeds`` (default: cfg.seed) of one configuration together, vmapped.

    With ``resume``, continue the run in ``run_dir`` from its last checkpoint. SIGINT or SIGTERM
    (from the start: compiling included) stops the run at the next chunk boundary, writes a checkpoint
    there and raises Interrupted; a second one stops it at once (KeyboardInterrupt, no checkpoint). A
    full disk raises DiskFull.
    """
    from ucgr.runs import checkpoint as ckpt

    # The signals only set a flag, checked at safe points: an exception raised by a signal handler can
    # land anywhere, even in a garbage-collection callback of JAX's, which swallows it.
    with ckpt.StopOnSignal() as stop:
        return _run(cfg, seeds, progress, run_dir, resume, stop)


def _run(cfg, seeds, progress, run_dir, resume, stop) -> RunResult:
    from tqdm.auto import tqdm

    from ucgr.runs import checkpoint as ckpt
    from ucgr.runs import loggers
    from ucgr.training import placement as parallel
    from ucgr.training.evaluate import first_found
    from ucgr.training.trainer import make_train

    cfg = validated(cfg)
    seeds = list(seeds) if seeds is not None else [cfg.seed]
    folder = RunFolder(run_dir or cfg.run_dir or default_run_dir(cfg), resume, cfg.keep_checkpoints)
    loggers.check(cfg.log)
    constrain, place = parallel.placement(cfg)
    trainer = make_train(cfg, constrain)
    pieces = trainer.compiled()
    keys = drive.seed_keys(seeds)
    like = jax.eval_shape(pieces.fresh, keys)   # shapes only: nothing is compiled or allocated
    drive.check_memory(cfg, like, len(seeds))
    bounds = drive.chunk_bounds(trainer.rounds_per_eval)
    # The buffer holds at most the run's own transitions: a short run's checkpoints stay small.
    need_one = ckpt.size_bound(like, (cfg.prefill_rounds + trainer.total_rounds) * cfg.unroll_length)
    with folder:   # a stop or a fault leaves through the folder, which says what it kept
        begun = folder.start(cfg, seeds, trainer.cfg, like, need_one)
        result = RunResult(run_dir=folder.path, rows=begun.rows)
        e0, q0 = begun.evaluation, begun.chunk
        done_rounds = cfg.prefill_rounds + e0 * trainer.rounds_per_eval + bounds[q0]
        if resume:
            carry = place(begun.carry)
            drive.check_position(carry, begun.checkpoint.name, done_rounds, cfg.steps_per_round)
        t_start = time.perf_counter()
        # steps done before this start count as initial, not as progress: the rate stays true on a resume
        bar = tqdm(total=trainer.total_steps * len(seeds), unit="step", unit_scale=True, dynamic_ncols=True,
                   disable=not progress, desc=f"{cfg.env} {cfg.method}",
                   initial=done_rounds * cfg.steps_per_round * len(seeds))
        if not resume:
            carry = pieces.chunk(place(pieces.fresh(keys)), 0, cfg.prefill_rounds, False)
            carry = jax.block_until_ready(pieces.after_prefill(carry))
        if stop.requested:   # before the first chunk: nothing trained since the start or the checkpoint
            bar.close()
            raise Interrupted(f"interrupted before training resumed; {begun.checkpoint.name} is unchanged. Resume "
                              f"with: ucgr train --resume {folder.path}" if resume else
                              "interrupted before training started: nothing to save; run the same command again")
        bar.write(f"{cfg.env} {cfg.method}: {ratio_text(trainer.cfg)}")
        bar.write(folder.disk_line)
        if resume:
            bar.write(f"resumed from {begun.checkpoint.name}: evaluation {e0}, chunk {q0}")
        clock = drive.Clock(t_start)
        live = loggers.make(cfg.log, folder.path, seeds)
        for e in range(e0, cfg.num_evals):
            carry = drive.interval(pieces, carry, e, e * trainer.rounds_per_eval, bounds, q0 if e == e0 else 0,
                                   cfg.steps_per_round * len(seeds), clock, bar, stop)
            result.compile_time = clock.first_update
            carry, metrics, picture = pieces.evaluate(carry)
            metrics, picture = jax.device_get(metrics), jax.device_get(picture)
            steps, last = int(metrics["env_steps"][0]), e + 1 == cfg.num_evals
            result.wall_time = time.perf_counter() - t_start
            rows = [{"seed": s, "eval": e + 1, "env_steps": steps, "wall_time": round(result.wall_time, 3),
                     "steps_per_sec": round(clock.sps, 1), **{k: float(v[i]) for k, v in metrics.items()
                                                              if k != "env_steps"}} for i, s in enumerate(seeds)]
            result.rows.extend(rows)
            final = None if not last else {
                "wall_time": result.wall_time, "time_to_first_update": result.compile_time, "env_steps": steps,
                "steps_per_sec": clock.sps, "seeds": seeds, "env_steps_per_update": begun.resolved["env_steps_per_update"],
                "final": {k: v for k, v in rows[-1].items() if "/" in k},
                "eval_goal_first_found": first_found(trainer.found_slices, carry, seeds)}
            keep = (e + 1) % cfg.checkpoint_every == 0 or last
            frame = folder.evaluated(rows, e + 1, trainer, jax.tree.map(lambda x: x[0], picture),
                                     carry if keep else None, final)
            live.rows(rows)
            if frame is not None:
                live.image("curriculum", frame, steps)
            bar.set_postfix({"sps": f"{clock.sps:,.0f}", "easy": f"{np.mean(metrics['easy/success']):.2f}",
                             "hard": f"{np.mean(metrics['hard/success']):.2f}"}, refresh=True)
        bar.close()
        live.close()
    result.env_steps = int(np.asarray(carry.env_steps)[0])
    return result
