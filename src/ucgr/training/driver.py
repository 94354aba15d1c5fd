"""Drive a compiled training run: checks, chunks, evaluations, progress and faults. Every file the run
writes is its ``RunFolder``'s (``ucgr.runs.folder``); the compiled pieces are the Trainer's.

The driver calls the Trainer's pure pieces, vmapped over seeds, chunk by chunk: an evaluation
interval is cut into near-equal chunks (``chunk_bounds``), and between two chunks the driver only
checks the values are finite, reports the progress and looks for a stop. After each evaluation it
appends one whole row per seed to the metrics files (flushed and fsynced, so an interrupted run
leaves only whole rows behind) and calls ``progress_fn(step, metrics)``. Before compiling it checks
the training state fits this machine (``check_memory``) and, on a resume, that the checkpoint sits
where its name says (``check_position``).

What it says goes to the ``ucgr.training.driver`` logger; the progress of each chunk, for whoever
draws a bar (the command line), to ``ucgr.training.driver.progress`` (``Progress``).

Exit codes of ``ucgr train`` (see docs/reliability.md): 2 bad input (ConfigError), 3 a non-finite
value (NonFiniteError), 4 a full disk mid-run (DiskFull), 130 interrupted (Interrupted).
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import jax
import numpy as np

from ucgr.config.checks import validated
from ucgr.config.defaults import ratio_text
from ucgr.config.settings import Config
from ucgr.errors import ConfigError, Interrupted, NonFiniteError, StopRequested
from ucgr.runs import checkpoint as ckpt
from ucgr.runs import loggers
from ucgr.runs.folder import RunFolder
from ucgr.training import trainer as training   # training.make_train looked up at each run (tests replace it)
from ucgr.training.placement import placement

log = logging.getLogger(__name__)
PROGRESS = logging.getLogger(__name__ + ".progress")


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


# ------------------------------------------------------------------------------------------------
# The arithmetic and the checks before compiling

def seed_keys(seeds):
    """One PRNG key per seed, stacked: what the vmapped pieces take."""
    return jax.vmap(jax.random.PRNGKey)(np.asarray(seeds, np.uint32))


def chunk_bounds(rounds: int, target: int = 10) -> list[int]:
    """Round offsets that split an evaluation interval into ``min(target, rounds)`` near-equal chunks,
    from 0 to ``rounds``: the progress, the stop check and a mid-interval checkpoint come at each.
    The round count is traced, so chunks of unequal length run one compiled program (an interval of
    a prime number of rounds is not one long chunk)."""
    n = max(1, min(target, rounds))
    return [q * rounds // n for q in range(n + 1)]


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def state_bytes(state_shape) -> int:
    """Bytes of the training state (what a checkpoint holds), from its shapes alone."""
    return sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree.leaves(state_shape))


def check_memory(cfg, state_shape, n_seeds: int) -> None:
    """Refuse, before compiling, a run whose training state alone cannot fit in this machine's memory
    (the replay buffer dominates it: buffer_size x (observation + goal) floats per seed)."""
    have, need = physical_memory(), state_bytes(state_shape)
    if have and cfg.devices == 1 and need > 0.8 * have:
        per_seed = need / n_seeds / 2 ** 30
        raise ConfigError(
            f"the training state needs {need / 2 ** 30:.1f} GiB ({per_seed:.1f} GiB per seed, mostly the replay "
            f"buffer of {cfg.buffer_size} transitions) but this machine has {have / 2 ** 30:.1f} GiB; "
            f"lower --buffer-size or --num-seeds")


def check_position(state, name: str, rounds: int, steps_per_round: int) -> None:
    """A checkpoint's environment steps match the round its name says (a release that split the
    evaluation interval into other chunks would resume from the wrong round)."""
    steps = np.asarray(jax.device_get(state.carry.env_steps)).ravel()
    if not np.all(steps == rounds * steps_per_round):
        raise ConfigError(f"checkpoint {name} holds {int(steps[0]):,} environment steps per seed, not the "
                          f"{rounds * steps_per_round:,} its chunk number means here (written by a release that "
                          f"split evaluation intervals differently); remove it to resume from the one before")


# ------------------------------------------------------------------------------------------------
# The chunk loop, its clock and its progress

@dataclass
class Clock:
    """When the first update came (compilation included) and the training rate since, chunk by chunk;
    the run's wall time, ``before`` (its earlier starts' seconds, on a resume) included."""
    t_start: float
    before: float = 0.0
    first_update: float | None = None
    train_time: float = 0.0
    trained_steps: int = 0

    def chunk(self, seconds: float, steps: int):
        if self.first_update is None:
            self.first_update = time.perf_counter() - self.t_start
        else:
            self.train_time += seconds
            self.trained_steps += steps

    def wall_time(self) -> float:
        return self.before + time.perf_counter() - self.t_start

    @property
    def sps(self) -> float:
        return self.trained_steps / self.train_time if self.trained_steps else float("nan")


class Progress:
    """A run's progress as DEBUG records of ``ucgr.training.driver.progress``, each with a ``progress``
    attribute: ``{"event": "start", "desc", "total", "initial"}`` (steps, all seeds together),
    ``{"event": "advance", "steps"}`` after each chunk, ``{"event": "postfix", "values"}`` after each
    evaluation and ``{"event": "close"}`` when the run ends, however it ends. The command line draws
    its bar from them; ``on=False`` logs none."""

    def __init__(self, on: bool):
        self.on = on

    def _event(self, text: str, **event):
        if self.on:
            PROGRESS.debug(text, extra={"progress": event})

    def start(self, desc: str, total: int, initial: int):
        self._event(f"{desc}: {initial:,} of {total:,} steps", event="start", desc=desc, total=total, initial=initial)

    def advance(self, steps: int):
        self._event(f"{steps:,} steps more", event="advance", steps=steps)

    def postfix(self, values: dict):
        self._event(", ".join(f"{k} {v}" for k, v in values.items()), event="postfix", values=values)

    def close(self):
        self._event("the run ended", event="close")


def interval(pieces, state, evaluation: int, first_round: int, bounds, q_first: int, steps_per_round: int,
             clock: Clock, bar: Progress, stop):
    """The chunks of evaluation interval ``evaluation`` (its rounds from ``first_round``) from chunk
    ``q_first``, progress after each. A chunk that leaves a non-finite value raises NonFiniteError;
    a signal, StopRequested with the state after the chunk (a second one: KeyboardInterrupt)."""
    for q in range(q_first, len(bounds) - 1):
        t0 = time.perf_counter()
        n_rounds = bounds[q + 1] - bounds[q]
        state = jax.block_until_ready(pieces.chunk(state, first_round + bounds[q], n_rounds, True))
        clock.chunk(time.perf_counter() - t0, n_rounds * steps_per_round)
        bad = [k for k, ok in jax.device_get(pieces.finite(state)).items() if not np.all(ok)]
        if bad:
            raise NonFiniteError(f"non-finite {', '.join(bad)} during evaluation interval {evaluation + 1} "
                                 f"(by env step {int(np.asarray(state.carry.env_steps)[0]):,})")
        bar.advance(n_rounds * steps_per_round)
        if stop.at_once:   # a second signal whose KeyboardInterrupt was lost (raised in a callback)
            raise KeyboardInterrupt
        if stop.requested:
            raise StopRequested(state, evaluation, q + 1, clock.wall_time())
    return state


# ------------------------------------------------------------------------------------------------
# The run

def run(cfg: Config, seeds: Sequence[int] | None = None, progress: bool = True,
        run_dir: str | os.PathLike | None = None, resume: bool = False,
        progress_fn: Callable[[int, dict], None] | None = None) -> RunResult:
    """Train ``seeds`` (default: cfg.seed) of one configuration together, vmapped.

    With ``resume``, continue the run in ``run_dir`` from its last checkpoint. SIGINT or SIGTERM
    (from the start: compiling included) stops the run at the next chunk boundary, writes a checkpoint
    there and raises Interrupted; a second one stops it at once (KeyboardInterrupt, no checkpoint). A
    full disk raises DiskFull. ``progress``: report each chunk (``Progress``). ``progress_fn(step,
    metrics)`` is called on the host after every evaluation, once its files are written: ``step`` the
    environment steps per seed, ``metrics`` the evaluation's numbers, each a float, the mean over seeds.
    """
    # The signals only set a flag, checked at safe points: an exception raised by a signal handler can
    # land anywhere, even in a garbage-collection callback of JAX's, which swallows it.
    with ckpt.StopOnSignal() as stop:
        return _run(cfg, seeds, progress, run_dir, resume, stop, progress_fn)


def _run(cfg, seeds, progress, run_dir, resume, stop, progress_fn) -> RunResult:
    cfg = validated(cfg)
    seeds = list(seeds) if seeds is not None else [cfg.seed]
    loggers.check(cfg.log)   # before the folder is made: a missing package leaves no empty run folder
    folder = RunFolder(run_dir or cfg.run_dir or default_run_dir(cfg), resume, cfg.keep_checkpoints)
    constrain, place = placement(cfg)
    trainer = training.make_train(cfg, constrain)
    pieces = trainer.compiled()
    keys = seed_keys(seeds)
    like = jax.eval_shape(pieces.fresh, keys)   # shapes only: nothing is compiled or allocated
    check_memory(cfg, like, len(seeds))
    bounds = chunk_bounds(trainer.rounds_per_eval)
    # The buffer holds at most the run's own transitions: a short run's checkpoints stay small.
    need_one = ckpt.size_bound(like, (cfg.prefill_rounds + trainer.total_rounds) * cfg.unroll_length)
    bar = Progress(progress)
    with folder:   # a stop or a fault leaves through the folder, which says what it kept
        begun = folder.start(cfg, seeds, trainer.cfg, like, need_one)
        live = loggers.make(cfg.log, folder.path, seeds)   # live views beside the metrics files
        result = RunResult(run_dir=folder.path, rows=begun.rows)
        e0, q0 = begun.evaluation, begun.chunk
        done_rounds = cfg.prefill_rounds + e0 * trainer.rounds_per_eval + bounds[q0]
        if resume:
            state = place(begun.state)
            check_position(state, begun.checkpoint.name, done_rounds, cfg.steps_per_round)
        t_start = time.perf_counter()
        # steps done before this start count as initial, not as progress: the rate stays true on a resume
        bar.start(f"{cfg.env} {cfg.method}", trainer.total_steps * len(seeds),
                  done_rounds * cfg.steps_per_round * len(seeds))
        try:
            if not resume:
                state = pieces.chunk(place(pieces.fresh(keys)), 0, cfg.prefill_rounds, False)
                state = jax.block_until_ready(pieces.after_prefill(state))
            if stop.requested:   # before the first chunk: nothing trained since the start or the checkpoint
                raise Interrupted(f"interrupted before training resumed; {begun.checkpoint.name} is unchanged. "
                                  f"Resume with: ucgr train --resume {folder.path}" if resume else
                                  "interrupted before training started: nothing to save; run the same command again")
            log.info(f"{cfg.env} {cfg.method}: {ratio_text(trainer.cfg)}")
            log.info(folder.disk_line)
            if resume:
                log.info(f"resumed from {begun.checkpoint.name}: evaluation {e0}, chunk {q0}")
            clock = Clock(t_start, begun.wall_time)
            for e in range(e0, cfg.num_evals):
                state = interval(pieces, state, e, e * trainer.rounds_per_eval, bounds, q0 if e == e0 else 0,
                                 cfg.steps_per_round * len(seeds), clock, bar, stop)
                result.compile_time = clock.first_update
                state, metrics, picture = pieces.evaluate(state)
                metrics, picture = jax.device_get(metrics), jax.device_get(picture)
                steps, last = int(metrics["env_steps"][0]), e + 1 == cfg.num_evals
                result.wall_time = clock.wall_time()
                rows = [{"seed": s, "eval": e + 1, "env_steps": steps, "wall_time": round(result.wall_time, 3),
                         "steps_per_sec": round(clock.sps, 1), **{k: float(v[i]) for k, v in metrics.items()
                                                                  if k != "env_steps"}} for i, s in enumerate(seeds)]
                result.rows.extend(rows)
                final = None if not last else {
                    "wall_time": result.wall_time, "time_to_first_update": result.compile_time, "env_steps": steps,
                    "steps_per_sec": clock.sps, "seeds": seeds,
                    "env_steps_per_update": begun.resolved["env_steps_per_update"],
                    "final": {k: v for k, v in rows[-1].items() if "/" in k},
                    "eval_goal_first_found": trainer.watch.first_found(state.monitor, seeds)}
                keep = (e + 1) % cfg.checkpoint_every == 0 or last
                frame = folder.evaluated(rows, e + 1, trainer, jax.tree.map(lambda x: x[0], picture),
                                         state if keep else None, final)
                live.rows(rows)
                if frame is not None:
                    live.image("curriculum", frame, steps)
                bar.postfix({"sps": f"{clock.sps:,.0f}", "easy": f"{np.mean(metrics['easy/success']):.2f}",
                             "hard": f"{np.mean(metrics['hard/success']):.2f}"})
                if progress_fn is not None:   # on the host, between compiled chunks
                    progress_fn(steps, {**{k: float(np.mean(v)) for k, v in metrics.items() if k != "env_steps"},
                                        "wall_time": result.wall_time, "steps_per_sec": clock.sps})
        finally:
            bar.close()
        live.close()
    result.env_steps = int(np.asarray(state.carry.env_steps)[0])
    return result
