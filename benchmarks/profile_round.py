"""Time the pieces of a training round (updates alone, acting alone) for one config."""
import sys, time
import jax, jax.numpy as jnp
from ucgr.config import Config
from ucgr.train import make_train
from ucgr.crl import buffer as replay

def timeit(f, *a, reps=5):
    jax.block_until_ready(f(*a)); ts = []
    for _ in range(reps):
        t = time.perf_counter(); jax.block_until_ready(f(*a)); ts.append(time.perf_counter() - t)
    return sorted(ts)[len(ts)//2]

kw = dict(a.split("=") for a in sys.argv[1:])
cfg = Config(**{k: type(getattr(Config(), k))(v) if getattr(Config(), k) is not None else float(v) for k, v in kw.items()})
tr = make_train(cfg)
c = jax.jit(tr.init)(jax.random.PRNGKey(0))
n = 8
def updates(c):
    def up(ls, k):
        b = replay.sample(c.buffer, k, cfg.batch_size, cfg.gamma)
        return tr.learner.update(ls, b, k)[0], None
    return jax.lax.scan(up, c.learner, jax.random.split(c.key, n * cfg.updates_per_round))[0]
def sample_only(c):
    def sm(acc, k):
        b = replay.sample(c.buffer, k, cfg.batch_size, cfg.gamma)
        return acc + jnp.sum(b.goal), None
    return jax.lax.scan(sm, 0.0, jax.random.split(c.key, n * cfg.updates_per_round))[0]
def acting(c):
    def ro(c, k):
        return tr._rollout(c, c.goal, k, False), None
    return jax.lax.scan(ro, c, jax.random.split(c.key, n))[0]
rounds = jax.jit(lambda c: tr.run_rounds(c, 0, n))
tu = timeit(jax.jit(updates), c); ts = timeit(jax.jit(sample_only), c); ta = timeit(jax.jit(acting), c); tr_ = timeit(rounds, c)
steps = n * cfg.steps_per_round
print(f"{n} rounds: updates {tu*1e3:.0f} ms (sampling {ts*1e3:.0f} ms), acting {ta*1e3:.0f} ms, full rounds {tr_*1e3:.0f} ms"
      f" -> {steps/tr_:,.0f} env steps/s; update-only {n*cfg.updates_per_round/tu:,.0f} updates/s")
