"""Throughput benchmarks: random actions, acting alone, updates alone, full training, vmapped seeds, peak memory.

Every figure is the median of ``reps`` timed calls after a warm-up call that compiles; compilation
time is reported apart. When several methods, Navix input codings or seed counts are measured, their
repetitions are interleaved so that load from elsewhere on the machine hits them alike.
"""

from __future__ import annotations

import logging
import resource
import time
from typing import Sequence

import jax
import jax.numpy as jnp

from ucgr.config.checks import validate
from ucgr.config.defaults import PAPER_STEPS_PER_UPDATE, paper_updates_per_round, ratio_text
from ucgr.config.settings import Config
from ucgr.crl import buffer as replay
from ucgr.training.trainer import make_train

log = logging.getLogger(__name__)


def _timed(fn, state, reps_state):
    t = time.perf_counter()
    out = jax.block_until_ready(fn(state, *reps_state))
    return out, time.perf_counter() - t


class _Case:
    """One compiled function and its state, timed call by call."""

    def __init__(self, name, fn, state, steps_per_call, args_of_call=lambda i: ()):
        self.name, self.fn, self.state, self.steps = name, fn, state, steps_per_call
        self.args_of_call = args_of_call
        t0 = time.perf_counter()
        self.state = jax.block_until_ready(fn(state, *args_of_call(0)))
        self.compile_s = time.perf_counter() - t0
        self.times = []
        self.calls = 1

    def once(self):
        self.state, dt = _timed(self.fn, self.state, self.args_of_call(self.calls))
        self.calls += 1
        self.times.append(dt)

    def report(self):
        med = sorted(self.times)[len(self.times) // 2]
        out = {"per_sec": self.steps / med, "median_s": med, "compile_s": self.compile_s, "reps": len(self.times)}
        if hasattr(self, "flops"):
            out["flops_each"] = self.flops
        if hasattr(self, "shape"):
            out["batch_width_hidden"] = list(self.shape)
        return out


def _matmul_case(method: str, batch: int, width: int, hidden: int, n: int) -> _Case:
    """The CPU's f32 matmul rate at the shapes of the update's first layer: ``n`` times a (batch, width) input
    through a (width, hidden) layer and back (what the encoders' first layer does, forward and
    backward), one compiled scan. Timed in turn with the other cases, so its rate and the update's
    are measured under the same load; its "steps" are FLOPs, so ``per_sec`` is FLOP/s."""
    def fn(s):
        x, w = s

        def body(x, _):
            return x + 1e-6 * ((x @ w) @ w.T), None
        return jax.lax.scan(body, x, None, length=n)[0], w

    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    state = (jax.random.normal(k1, (batch, width)), jax.random.normal(k2, (width, hidden)) / width ** 0.5)
    case = _Case(f"{method}/matmul", jax.jit(fn), state, n * 4 * batch * width * hidden)
    case.shape = (batch, width, hidden)
    return case


def _cases(cfg: Config, rounds: int, seeds: Sequence[int], parts: bool):
    tr = make_train(cfg)
    cfg = tr.cfg   # with the action space's defaults filled in
    cases = []
    t0 = time.perf_counter()
    state = jax.block_until_ready(jax.jit(tr.init)(jax.random.PRNGKey(0)))
    carry = state.carry
    init_s = time.perf_counter() - t0
    if parts:
        def acting(st):
            def body(st, k):
                return tr.rollout(st, st.carry.goal, k, learning=True), None
            return jax.lax.scan(body, st, jax.random.split(st.carry.key, rounds))[0]

        def updates(st):
            c = st.carry

            def body(ls, k):
                b = replay.sample(c.buffer, k, cfg.batch_size, cfg.gamma)
                return tr.learner.update(ls, b, k)[0], None
            ls = jax.lax.scan(body, c.learner, jax.random.split(c.key, rounds * cfg.updates_per_round))[0]
            return st._replace(carry=c._replace(learner=ls, key=jax.random.fold_in(c.key, 1)))

        def random_acting(st):
            def body(st, k):
                return tr.rollout(st, st.carry.goal, k, learning=False), None
            return jax.lax.scan(body, st, jax.random.split(st.carry.key, rounds))[0]

        cases.append(_Case(f"{cfg.method}/random_acting", jax.jit(random_acting), state, rounds * cfg.steps_per_round))
        cases.append(_Case(f"{cfg.method}/acting", jax.jit(acting), state, rounds * cfg.steps_per_round))
        cases.append(_Case(f"{cfg.method}/updates", jax.jit(updates), state, rounds * cfg.updates_per_round))
        eval_steps = len(tr.eval_sets) * len(tr.eval_policies) * cfg.eval_episodes * tr.task.episode_length
        def evaluate(st):
            st2, m, _ = tr.evaluate(st)
            # Keep the metrics alive, or XLA drops the whole evaluation rollout as dead code.
            stats = st2.monitor.stats
            return st2._replace(monitor=st2.monitor._replace(stats={**stats, "n": stats["n"] + 0.0 * m["easy/success"]}))

        cases.append(_Case(f"{cfg.method}/evaluate", jax.jit(evaluate), state, eval_steps))
        # XLA's own count for one update (a scan's cost analysis counts its body once, so not the case above).
        one = jax.jit(lambda ls, buf, k: tr.learner.update(ls, replay.sample(buf, k, cfg.batch_size, cfg.gamma), k)[0])
        cost = one.lower(carry.learner, carry.buffer, carry.key).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, (list, tuple)) else cost
        cases[-2].flops = float((cost or {}).get("flops", float("nan")))
        cases.append(_matmul_case(cfg.method, cfg.batch_size, tr.learner.obs_in(jnp.zeros((1, tr.task.obs_dim))).shape[-1],
                                  cfg.hidden, rounds * cfg.updates_per_round))
    for n in seeds:
        c = state if n == 1 else jax.block_until_ready(
            jax.jit(tr.init_seeds)(jax.vmap(jax.random.PRNGKey)(jnp.arange(n, dtype=jnp.uint32))))
        f = (jax.jit(tr.run_rounds, static_argnums=2) if n == 1 else
             jax.jit(jax.vmap(tr.run_rounds, in_axes=(0, None, None)), static_argnums=2))
        cases.append(_Case(f"{cfg.method}/train/seeds={n}", f, c, n * rounds * cfg.steps_per_round,
                           lambda i: (i * rounds, rounds)))
    return cases, init_s, cfg


def _paper_text(cfg: Config) -> str:
    """Whether ``cfg``'s (resolved) ratio is the paper's, and if not the flag that gives it."""
    if cfg.steps_per_round / cfg.updates_per_round == PAPER_STEPS_PER_UPDATE:
        return "the paper's ratio (JaxGCRL's)"
    return (f"the paper's 1 per {PAPER_STEPS_PER_UPDATE} is --updates-per-round "
            f"{paper_updates_per_round(cfg.steps_per_round)}")


def peak_memory() -> dict:
    out = {"host_peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    stats = jax.devices()[0].memory_stats() if hasattr(jax.devices()[0], "memory_stats") else None
    if stats and "peak_bytes_in_use" in stats:
        out["device_peak_mib"] = stats["peak_bytes_in_use"] / 2 ** 20
    return out


def bench(cfg: Config, methods: Sequence[str] | None = None, seeds: Sequence[int] = (1,), rounds: int = 8,
          reps: int = 5, parts: bool = True, codings: Sequence[str] | None = None) -> dict:
    """Measure ``methods`` (default: cfg.method) at otherwise identical settings; each figure is also
    said on the ``ucgr.training.bench`` logger. ``codings``: Navix input codings (``--navix-obs``
    values) to measure each method at, one section each, named ``method:coding`` (default: cfg's
    own, the section named by the method alone)."""
    methods = list(methods or [cfg.method])
    variants = [(m, m, cfg.navix_obs) for m in methods] if not codings else [
        (f"{m}:{o}", m, o) for m in methods for o in codings]
    all_cases, results = [], {"config": validate(cfg).to_dict(), "device": str(jax.devices()[0]),
                               "rounds_per_call": rounds, "rounds_per_eval": cfg.rounds_per_eval, "methods": {}}
    for label, method, coding in variants:
        cases, init_s, resolved = _cases(validate(cfg.replace(method=method, navix_obs=coding)), rounds, seeds, parts)
        for c in cases:
            c.name = label + "/" + c.name.split("/", 1)[1]
        results["methods"][label] = {"init_and_prefill_s": init_s,
                                     "env_steps_per_update": resolved.steps_per_round / resolved.updates_per_round,
                                     "updates_per_round": resolved.updates_per_round}
        if codings:
            results["methods"][label]["navix_obs"] = coding
        m = label
        log.info(f"{m}: {ratio_text(resolved)}; {_paper_text(resolved)}")
        all_cases += cases
        log.info(f"compiled {m}: " + ", ".join(f"{c.name.split('/', 1)[1]} {c.compile_s:.1f}s" for c in cases))
    for _ in range(reps):
        for c in all_cases:
            c.once()
    for c in all_cases:
        m, what = c.name.split("/", 1)
        results["methods"][m][what] = c.report()
    results["memory"] = peak_memory()
    for m, r in results["methods"].items():
        if "acting" in r:
            log.info(f"{m:5s} random actions {r['random_acting']['per_sec']:>12,.0f} env steps/s "
                     f"({cfg.n_envs} envs, with auto-reset and buffer inserts)")
            log.info(f"{m:5s} acting alone   {r['acting']['per_sec']:>12,.0f} env steps/s")
            u = r["updates"]
            log.info(f"{m:5s} updates alone  {u['per_sec']:>12,.1f} updates/s (batch {cfg.batch_size}; "
                     f"{u['flops_each'] / 1e6:.0f} MFLOP each, {u['flops_each'] * u['per_sec'] / 1e9:.1f} GFLOP/s)")
            mm = r["matmul"]
            r["update_share_of_matmul_rate"] = u["flops_each"] * u["per_sec"] / mm["per_sec"]
            log.info(f"{m:5s} plain matmul   {mm['per_sec'] / 1e9:>12,.1f} GFLOP/s at the first layer's shapes "
                     f"({' x '.join(map(str, mm['batch_width_hidden']))}): the update runs at "
                     f"{100 * r['update_share_of_matmul_rate']:.0f}% of it")
            # Where a training round's time goes, from the parts' rates.
            t = r[f"train/seeds={seeds[0]}"]["per_sec"] / seeds[0]
            steps_per_round = r["env_steps_per_update"] * r["updates_per_round"]
            share = {"updates": r["updates_per_round"] / u["per_sec"] * t / steps_per_round,
                     "acting": t / r["acting"]["per_sec"]}
            r["round_shares"] = share
            log.info(f"{m:5s} of a training round's time, updates alone take {100 * share['updates']:.0f}%, acting "
                     f"alone {100 * share['acting']:.0f}% (timed apart, so the two need not sum to 100%)")
            ev = r["evaluate"]["median_s"]
            interval = results["rounds_per_eval"] * cfg.steps_per_round / r[f"train/seeds={seeds[0]}"]["per_sec"] * seeds[0]
            log.info(f"{m:5s} one evaluation {ev:>12.3f} s ({100 * ev / (ev + interval):.1f}% of an evaluation interval)")
        base = None
        for n in seeds:
            t = r[f"train/seeds={n}"]
            base = base or t["per_sec"]
            log.info(f"{m:5s} training, {n} seed{'s' if n > 1 else ' '} {t['per_sec']:>10,.0f} env steps/s in all"
                     f" ({t['per_sec'] / base:.2f}x one seed; compile {t['compile_s']:.1f}s)")
    if codings and len(codings) > 1:
        for m in methods:
            ref = results["methods"][f"{m}:{codings[0]}"]["train/seeds=1"]["per_sec"] if 1 in seeds else None
            for o in codings[1:]:
                if ref:
                    r = results["methods"][f"{m}:{o}"]
                    r["ratio_to_first_coding"] = r["train/seeds=1"]["per_sec"] / ref
                    log.info(f"{m}: training throughput at {o} / at {codings[0]} = {r['ratio_to_first_coding']:.2f}")
    elif "crl" in results["methods"] and len(methods) > 1:
        ref = results["methods"]["crl"]["train/seeds=1"]["per_sec"]
        for m in methods:
            if m != "crl":
                ratio = results["methods"][m]["train/seeds=1"]["per_sec"] / ref
                results["methods"][m]["ratio_to_crl"] = ratio
                log.info(f"{m}/crl training throughput = {ratio:.3f}")
    mem = results["memory"]
    log.info("peak memory: host RSS {:.0f} MiB".format(mem["host_peak_rss_mib"]) +
             (f", device {mem['device_peak_mib']:.0f} MiB" if "device_peak_mib" in mem else ""))
    return results
