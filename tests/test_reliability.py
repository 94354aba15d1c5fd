"""Long runs survive: exact resume after SIGINT, SIGTERM and SIGKILL, a full disk, non-finite values;
checkpoints (compact, pruned, every N evaluations), config files, --allow-change."""

import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ucgr import cli
from ucgr.training.driver import run

TIMING = {"wall_time", "steps_per_sec"}

TINY = ["--env", "pointmaze-u", "--method", "ucgr", "--num-envs", "16", "--unroll-length", "8",
        "--updates-per-round", "2", "--batch-size", "32", "--hidden", "32", "--repr-dim", "16",
        "--prefill-steps", "256", "--buffer-size", "4096", "--eval-episodes", "8", "--ucgr-subset", "4"]

# The run the interruption tests stop and resume: 6 evaluations of 4 rounds each, one round a chunk
# (so a stop lands inside an interval), a checkpoint every 2 evaluations. About 0.1 s an interval here.
SIG = {"env": "pointmaze-u", "method": "ucgr", "num_envs": 16, "unroll_length": 8, "updates_per_round": 2,
       "batch_size": 32, "hidden": 32, "repr_dim": 16, "prefill_steps": 256, "buffer_size": 4096,
       "eval_episodes": 8, "ucgr_subset": 4, "steps": 256 + 6 * 4 * 128, "num_evals": 6, "checkpoint_every": 2,
       "keep_checkpoints": 10}


def _args(settings):
    return [a for k, v in settings.items() for a in (f"--{k.replace('_', '-')}", str(v))]


SIG_ARGS = _args(SIG)


def _rows(d):
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING}
            for line in (d / "metrics.jsonl").read_text().splitlines()]


def _whole_rows(d) -> int:
    p = d / "metrics.jsonl"
    return p.read_text().count("\n") if p.exists() else 0


def _names(d):
    return sorted(p.name for p in (d / "checkpoints").glob("*"))


def _ucgr(args, **kw):
    return subprocess.run([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *args], capture_output=True,
                          text=True, **kw)


def _train(*args):
    """``ucgr train`` in this process (the compiled programs are shared with the other tests)."""
    cli.main(["train", "--quiet", *args])


def _exit_code(*args) -> int:
    with pytest.raises(SystemExit) as e:
        _train(*args)
    return e.value.code


def _wait(cond, p, what, timeout=120):
    """Wait for ``cond()`` (a file the run writes) while the run ``p`` is still going."""
    deadline = time.time() + timeout
    while not cond():
        assert p.poll() is None, f"the run ended (exit code {p.returncode}) before {what}"
        assert time.time() < deadline, f"no {what} after {timeout} s"
        time.sleep(0.01)


@pytest.fixture(scope="module", autouse=True)
def cache_every_program():
    """This module's runs and subprocesses compile the same few programs again and again: keep even the
    quick ones (under the command line's 1 s) in the session's compilation cache."""
    import jax

    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    yield
    jax.config.update("jax_persistent_cache_min_compile_time_secs", old)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The SIG run done in one go (``ucgr train``, in this process): its directory."""
    d = tmp_path_factory.mktemp("reference") / "run"
    _train(*SIG_ARGS, "--run-dir", str(d))
    assert [r["eval"] for r in _rows(d)] == [1, 2, 3, 4, 5, 6]
    return d


def _copy(reference, tmp_path, keep_until: int):
    """The reference run as a SIGKILL after evaluation ``keep_until``'s checkpoint could leave it."""
    d = tmp_path / "run"
    shutil.copytree(reference, d)
    for p in (d / "checkpoints").glob("*.npz"):
        if int(p.name[5:10]) > keep_until:
            p.unlink()
    (d / "summary.json").unlink()
    return d


# ------------------------------------------------------------------------------------------------
# interruptions: the resumed run's rows are the uninterrupted run's

def test_resume_is_bit_exact(tiny_cfg, tmp_path):
    """A run stopped after its second checkpoint (evaluation 2 of 4) and resumed writes the rows and
    the summary of the run done in one go: evaluations 3 and 4 are trained again from the checkpoint
    (the rows a stopped run had written after it, here replaced by wrong values, are cut and rewritten)."""
    cfg = tiny_cfg.replace(method="mega", num_evals=4, steps=256 + 4 * 3 * 128, keep_checkpoints=10)
    run(cfg, progress=False, run_dir=tmp_path / "whole")
    # The run as a stop after evaluation 3 could leave it: checkpoints up to evaluation 2, rows of
    # evaluation 3 (here wrong: a resume that kept them, or trained nothing, shows them), no summary.
    part = tmp_path / "part"
    shutil.copytree(tmp_path / "whole", part)
    from ucgr.runs import checkpoint as ckpt

    for p in ckpt.all_checkpoints(part / "checkpoints"):
        if not p.name.startswith("ckpt_00002"):
            p.unlink()
    (part / "summary.json").unlink()
    rows = [json.loads(line) for line in (part / "metrics.jsonl").read_text().splitlines()]
    (part / "metrics.jsonl").write_text("".join(json.dumps({**r, "easy/success": -1.0} if r["eval"] == 3 else r) + "\n"
                                                for r in rows if r["eval"] <= 3))
    res = run(cfg, progress=False, run_dir=part, resume=True)
    assert [r["eval"] for r in res.rows] == [1, 2, 3, 4]
    assert json.loads((part / "resumes.jsonl").read_text().splitlines()[-1])["checkpoint"] == "ckpt_00002_000.npz"
    assert _rows(tmp_path / "whole") == _rows(part)
    summary = lambda d: {k: v for k, v in json.loads((d / "summary.json").read_text()).items()   # noqa: E731
                         if k not in ("wall_time", "time_to_first_update", "steps_per_sec")}
    assert summary(part) == summary(tmp_path / "whole")


def default_sigint():
    """A child that sees SIGINT as at a terminal, also when the suite runs as a background job (which
    starts its children with SIGINT ignored, and a run keeps an ignored signal ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_between_evaluations_then_resume_equals_the_run_in_one_go(sig, reference, tmp_path, capsys):
    d = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *SIG_ARGS, "--run-dir", str(d)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint)
    _wait(lambda: _whole_rows(d) >= 1, p, "the first metrics row")
    assert p.poll() is None
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Traceback" not in err
    assert "stopping at the next safe point" in err
    m = re.search(r"ucgr: interrupted; checkpoint (ckpt_(\d{5})_(\d{3})\.npz) written\. Resume with: "
                  r"ucgr train --resume (\S+)$", err.strip())
    assert m, err
    name, e, q = m.group(1), int(m.group(2)), int(m.group(3))
    # written at the signal: inside an interval (chunk >= 1), after the evaluations that have rows
    assert q >= 1 and 1 <= e < SIG["num_evals"], name
    assert {r["eval"] for r in _rows(d)} == set(range(1, e + 1))
    assert _names(d)[-1] == name and m.group(4) == str(d)
    from ucgr.runs import checkpoint as ckpt

    # The wall time counts on across the stop: the checkpoint keeps the run's seconds up to it.
    stopped_at = ckpt.saved_wall_time(d / "checkpoints" / name)
    before = [json.loads(line)["wall_time"] for line in (d / "metrics.jsonl").read_text().splitlines()]
    assert stopped_at > max(before)
    capsys.readouterr()
    _train("--resume", str(d))
    assert f"resumed from {name}: evaluation {e}, chunk {q}" in capsys.readouterr().out
    assert _rows(d) == _rows(reference)
    after = [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
    assert min(r["wall_time"] for r in after if r["eval"] > e) > stopped_at
    assert round(json.loads((d / "summary.json").read_text())["wall_time"], 3) == max(r["wall_time"] for r in after)


# Slow (three runs compiled with XLA's optimisations on, as a user's are): the tests above compile quickly.
@pytest.mark.slow
def test_resume_is_exact_without_the_quick_compile_variables(tmp_path, user_environ):
    """As a user runs (this session's quick-compile variables left out): SIGINT after the first
    evaluation, then --resume, gives the rows of the run done in one go."""
    whole, d = tmp_path / "whole", tmp_path / "run"
    done = _ucgr([*SIG_ARGS, "--run-dir", str(whole)], env=user_environ)
    assert done.returncode == 0, done.stderr
    p = subprocess.Popen([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *SIG_ARGS, "--run-dir", str(d)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=user_environ,
                         preexec_fn=default_sigint)
    _wait(lambda: _whole_rows(d) >= 1, p, "the first metrics row", timeout=600)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130 and "checkpoint ckpt_" in err, err
    resumed = subprocess.run([sys.executable, "-m", "ucgr.cli", "train", "--resume", str(d)], capture_output=True,
                             text=True, env=user_environ)
    assert resumed.returncode == 0 and "resumed from ckpt_" in resumed.stdout, resumed.stderr
    assert max(r["eval"] for r in _rows(d)) == SIG["num_evals"]
    assert _rows(d) == _rows(whole)


def test_sigkill_then_resume_equals_the_run_in_one_go(reference, tmp_path, capsys):
    d = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *SIG_ARGS, "--run-dir", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait(lambda: (d / "checkpoints" / "ckpt_00002_000.npz").exists(), p, "the checkpoint of evaluation 2")
    assert p.poll() is None, "the run had ended before the kill"
    p.kill()
    p.wait()
    assert p.returncode == -signal.SIGKILL
    evals = [r["eval"] for r in _rows(d)]   # whole rows only
    assert evals and max(evals) < SIG["num_evals"] and not (d / "summary.json").exists()
    lines = (d / "metrics.csv").read_text().splitlines()
    assert all(len(x.split(",")) == len(lines[0].split(",")) for x in lines)
    last = sorted(p.name for p in (d / "checkpoints").glob("*.npz"))[-1]
    # a checkpoint the kill cut short, named after the newest (the run may have left one itself)
    torn = d / "checkpoints" / f"ckpt_{SIG['num_evals'] - 1:05d}_000.npz.tmp"
    torn.write_bytes(b"PK\x03\x04 cut short")
    capsys.readouterr()
    _train("--resume", str(d))
    m = re.search(r"resumed from (ckpt_(\d{5})_000\.npz)", capsys.readouterr().out)
    assert m and m.group(1) == last and int(m.group(2)) >= 2
    assert _rows(d) == _rows(reference)
    assert not list((d / "checkpoints").glob("*.tmp"))


def test_second_ctrl_c_stops_at_once(tmp_path, monkeypatch, capsys):
    """The first Ctrl-C asks for a stop at the next safe point; a second one, before it, stops the run
    where it is: no checkpoint is written and no further chunk is trained."""
    from ucgr.runs import checkpoint as ckpt
    from ucgr.runs import files as rundir

    real_write, chunks_after = rundir.MetricsWriter.write, []

    def write_then_ctrl_c_twice(self, rows):
        real_write(self, rows)
        if rows[0]["eval"] == 1:
            stop = signal.getsignal(signal.SIGINT).__self__   # the run's StopOnSignal
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.time() + 10
            while not stop.requested and time.time() < deadline:
                time.sleep(0.001)
            assert stop.requested
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(10)   # the KeyboardInterrupt lands here
            chunks_after.append("not stopped")

    real_save = ckpt.save
    monkeypatch.setattr(rundir.MetricsWriter, "write", write_then_ctrl_c_twice)
    monkeypatch.setattr(ckpt, "save", lambda *a, **k: chunks_after.append("saved") or real_save(*a, **k))
    d = tmp_path / "run"
    t0 = time.time()
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 130
    assert time.time() - t0 < 60 and not chunks_after
    assert capsys.readouterr().err.strip() == "ucgr: interrupted"
    assert not list((d / "checkpoints").glob("*.npz"))
    assert [r["eval"] for r in _rows(d)] == [1]


def test_torn_last_metrics_row_is_dropped_on_resume(reference, tmp_path):
    d = _copy(reference, tmp_path, keep_until=4)
    whole = [line for line in (d / "metrics.jsonl").read_text().splitlines() if json.loads(line)["eval"] <= 4]
    (d / "metrics.jsonl").write_text("\n".join(whole) + "\n" + '{"seed": 0, "eval": 5, "env_st')
    csv = (d / "metrics.csv").read_text().splitlines()
    (d / "metrics.csv").write_text("\n".join(csv[:5]) + "\n" + csv[5][:10])
    _train("--resume", str(d))
    assert _rows(d) == _rows(reference)
    lines = (d / "metrics.csv").read_text().splitlines()
    assert len(lines) == 7 and all(len(x.split(",")) == len(lines[0].split(",")) for x in lines)


# ------------------------------------------------------------------------------------------------
# checkpoints: every N evaluations, the newest K kept, compact and exact

def _carry(rng, filled, seeds=2, cap=12, envs=3):
    """A carry shaped like the trainer's: a buffer (seed, slot, env, ...) filled up to ``filled`` slots."""
    from collections import namedtuple

    from ucgr.crl.buffer import Buffer

    def slots(*shape, dtype=np.float32, values=None):
        x = np.zeros((seeds, cap, envs) + shape, dtype)
        part = (seeds, filled, envs) + shape
        x[:, :filled] = values(part) if values else rng.normal(size=part)
        return x

    buf = Buffer(obs=slots(200, values=lambda s: rng.integers(0, 11, s)),   # grid codes (as floats)
                 action=slots(dtype=np.int32, values=lambda s: rng.integers(0, 7, s)),
                 next_goal=slots(2), ep_id=slots(dtype=np.int32, values=lambda s: rng.integers(0, 3, s)),
                 ptr=np.full(seeds, filled % cap, np.int32), count=np.full(seeds, filled, np.int32))
    C = namedtuple("C", "buffer onehot small wide cont key flags")
    return C(buf, (rng.random((seeds, 3000)) < 0.1).astype(np.float32),
             rng.integers(-3, 200, (seeds, 3000)).astype(np.float32),
             rng.integers(-1000, 30000, (seeds, 3000)).astype(np.int32),
             rng.normal(size=(seeds, 3000)).astype(np.float32),
             rng.integers(0, 2 ** 32, (seeds, 3000), dtype=np.uint32), rng.random((seeds, 5000)) < 0.5)


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_compact_checkpoints_restore_bit_for_bit(tmp_path):
    """The buffer's filled part only; 0/1 arrays as bits; whole numbers as uint8/int16; the rest as it
    is. Edge cases (-0.0, NaN, a fraction the first look missed) restore exactly too, and a format-1
    checkpoint (every leaf whole) still loads."""
    import jax

    from ucgr.runs import checkpoint as ckpt

    rng = np.random.default_rng(0)
    like_of = lambda c: jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype), c)
    c = _carry(rng, filled=5)
    path = ckpt.save(tmp_path / "a", c, 3, 1, keep=1)
    got, e, q, found = ckpt.load_latest(tmp_path / "a", like_of(c))
    assert (e, q, found) == (3, 1, path)
    assert all(_same_bits(x, y) for x, y in zip(jax.tree.leaves(c), jax.tree.leaves(got)))
    with np.load(path) as z:
        meta = json.loads(str(z["meta"][()]))["leaves"]
        encs = {i: meta.get(f"leaf_{i:05d}", {}).get("enc") for i in range(len(jax.tree.leaves(c)))}
        assert z["leaf_00000"].shape == (2, 5, 3, 200) and z["leaf_00000"].dtype == np.uint8   # filled part, uint8
    # obs, action, next_goal, ep_id, ptr, count, onehot, small, wide, cont, key, flags
    assert [encs[i] for i in range(12)] == ["int", None, None, None, None, None, "bits", "int", "int", None,
                                            None, "bits"]
    whole = sum(np.asarray(x).nbytes for x in jax.tree.leaves(c))
    assert path.stat().st_size < 0.5 * whole

    # edge cases, leaf by leaf
    late = np.repeat(np.float32(3), 80000)
    late[-1] = 2.5   # a fraction after the first 65,536 elements (the first look)
    nz = np.abs(np.round(rng.normal(size=5000))).astype(np.float32)
    nz[17] = -0.0
    nan = nz.copy()
    nan[5] = np.nan
    for name, x in {"a late fraction": late, "negative zero": nz, "nan": nan,
                    "float64 ints": np.arange(5000, dtype=np.float64), "int64": np.arange(-2500, 2500)}.items():
        stored, m = ckpt._encode(x, None)
        assert _same_bits(ckpt._decode(stored, m, x.dtype), x), name
        assert (m is None) == (name in ("a late fraction", "negative zero", "nan")), name
    # a buffer whose unfilled slots are not all zero (here a -0.0) is kept whole
    c2 = _carry(rng, filled=5)
    c2.buffer.next_goal[0, 9, 0, 0] = -0.0
    stored, m = ckpt._encode(c2.buffer.next_goal, (1, 5))
    assert stored.shape == c2.buffer.next_goal.shape and _same_bits(ckpt._decode(stored, m, np.float32),
                                                                     c2.buffer.next_goal)
    # format 1: what earlier releases wrote
    (tmp_path / "old").mkdir()
    with open(tmp_path / "old" / "ckpt_00002_000.npz", "wb") as f:
        np.savez(f, evals=2, chunks=0, **{f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(c))})
    got, e, q, _ = ckpt.load_latest(tmp_path / "old", like_of(c))
    assert (e, q) == (2, 0) and all(_same_bits(x, y) for x, y in zip(jax.tree.leaves(c), jax.tree.leaves(got)))


# ------------------------------------------------------------------------------------------------
# a full disk mid-run: one line, exit code 4, the last good checkpoint and every whole row kept

def _fail_fsync(monkeypatch, suffix: str, nth: int = 1, errno_: int = errno.ENOSPC):
    """os.fsync of the ``nth`` file whose name ends with ``suffix`` fails with ENOSPC (what a full disk
    does to a write that the page cache took; ``errno_``: EDQUOT for a quota); every other file is
    synced for real."""
    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("needs /proc/self/fd")
    real, seen = os.fsync, []

    def fsync(fd):
        if os.readlink(f"/proc/self/fd/{fd}").endswith(suffix):
            seen.append(fd)
            if len(seen) == nth:
                raise OSError(errno_, os.strerror(errno_))
        return real(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    return seen


def _disk_full_line(err, what, where, evals: int, run_dir, free=r"[\d,]+"):
    """The match of the one line a run stopped by a full disk prints: ``what`` it was writing and
    ``where`` (regexes), the last good checkpoint ckpt_00002_000.npz and ``evals`` evaluations kept."""
    return re.fullmatch(rf"ucgr: error: disk full: writing {what}(?: needs [\d,]+ bytes \(.+\))? in {re.escape(str(where))}, "
                        rf"{free} bytes free; kept the last good checkpoint ckpt_00002_000\.npz and {evals} "
                        rf"evaluation\(s\) of metrics rows; free space, then resume with: ucgr train --resume "
                        rf"{re.escape(str(run_dir))}", err)


def test_disk_full_at_a_checkpoint_stops_with_one_line_and_resumes(reference, tmp_path, monkeypatch, capsys):
    d = tmp_path / "run"
    _fail_fsync(monkeypatch, "ckpt_00004_000.npz.tmp")
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    m = re.fullmatch(r"ucgr: error: disk full: writing checkpoint ckpt_00004_000\.npz needs ([\d,]+) bytes "
                     r"\(.+\) in (\S+), [\d,]+ bytes free; kept the last good checkpoint ckpt_00002_000\.npz and "
                     r"4 evaluation\(s\) of metrics rows; free space, then resume with: ucgr train --resume (\S+)", err)
    assert m, err
    assert m.group(2) == str(d / "checkpoints") and m.group(3) == str(d)
    assert _names(d) == ["ckpt_00002_000.npz"]   # no partial file
    assert _rows(d) == _rows(reference)[:4]
    monkeypatch.undo()
    _train("--resume", str(d))
    assert _rows(d) == _rows(reference)
    need, real = int(m.group(1).replace(",", "")), (d / "checkpoints" / "ckpt_00004_000.npz").stat().st_size
    assert real <= need <= real + 16384, (need, real)


def test_disk_full_at_a_metrics_row_keeps_only_whole_rows(reference, tmp_path, monkeypatch, capsys):
    d = tmp_path / "run"
    _fail_fsync(monkeypatch, "metrics.jsonl", nth=3)   # evaluation 3's rows: the csv took them, the jsonl fails
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert _disk_full_line(err, "the metrics rows of evaluation 3", d, 2, d), err
    assert _rows(d) == _rows(reference)[:2]
    assert len((d / "metrics.csv").read_text().splitlines()) == 1 + 2   # cut back too: no half-written row
    assert _names(d) == ["ckpt_00002_000.npz"]


# ------------------------------------------------------------------------------------------------
# bad values, changed settings, config files

def _poison_critic_at(monkeypatch, evaluation: int):
    """Every trainer made from now on turns the critic's parameters into NaN at the start of the first
    chunk of evaluation interval ``evaluation`` (1-based), inside the compiled program."""
    import jax
    import jax.numpy as jnp

    from ucgr.training import trainer as train
    real_make = train.make_train

    def make_train(cfg, *args):
        tr = real_make(cfg, *args)
        real_rounds = tr.run_rounds

        def run_rounds(c, first_round, n, learning=True):
            bad = jnp.logical_and(jnp.asarray(first_round) == (evaluation - 1) * tr.rounds_per_eval,
                                  jnp.asarray(learning))
            ls = c.carry.learner
            critic = jax.tree.map(lambda x: jnp.where(bad, x * jnp.nan, x), ls.critic)
            return real_rounds(c._replace(carry=c.carry._replace(learner=ls._replace(critic=critic))), first_round, n,
                               learning)

        tr.run_rounds = run_rounds
        return tr

    monkeypatch.setattr(train, "make_train", make_train)


def test_non_finite_stops_with_exit_3_and_keeps_last_checkpoint(tmp_path, monkeypatch, capsys):
    d = tmp_path / "run"
    args = TINY + ["--steps", str(256 + 6 * 128 * 2), "--num-evals", "6", "--run-dir", str(d)]
    _poison_critic_at(monkeypatch, 4)
    assert _exit_code(*args) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "non-finite" in err and "interval 4" in err, err
    assert "ckpt_00003_000" in err
    names = sorted(p.name for p in (d / "checkpoints").glob("*.npz"))
    assert names[-1] == "ckpt_00003_000.npz", names
    assert len(_rows(d)) == 3


def test_checkpoint_settings_and_allow_change(reference, tmp_path, monkeypatch, capsys):
    """--checkpoint-every N writes a checkpoint every N evaluations and at the last; --keep-checkpoints K
    keeps the newest K; on --resume a changed setting is refused unless --allow-change names it, and
    is then used and recorded. A new run into a run directory that holds one is refused."""
    from ucgr.runs import checkpoint as ckpt

    assert _names(reference) == ["ckpt_00002_000.npz", "ckpt_00004_000.npz", "ckpt_00006_000.npz"]  # every 2
    d = _copy(reference, tmp_path, keep_until=2)
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 2   # a new run over it: refused
    assert capsys.readouterr().err.strip() == (f"ucgr: error: the run directory {d} holds an earlier run (metrics "
                                               f"rows or checkpoints); continue it with ucgr train --resume {d}, or "
                                               f"choose another --run-dir")
    assert _exit_code("--resume", str(d), "--keep-checkpoints", "1") == 2
    assert capsys.readouterr().err.strip() == ("ucgr: error: cannot resume with a changed configuration: "
                                               "keep_checkpoints was 10, now 1; pass --allow-change "
                                               "keep_checkpoints to allow it")
    assert _exit_code("--resume", str(d), "--keep-checkpoints", "1", "--allow-change", "keep_checkpoint") == 2
    assert "--allow-change: unknown setting 'keep_checkpoint'" in capsys.readouterr().err
    saved, real_save = [], ckpt.save
    monkeypatch.setattr(ckpt, "save", lambda ckdir, carry, e, q, keep, *rest: saved.append((e, q, keep)) or
                        real_save(ckdir, carry, e, q, keep, *rest))
    _train("--resume", str(d), "--keep-checkpoints", "1", "--checkpoint-every", "3",
           "--allow-change", "keep_checkpoints,checkpoint-every")
    assert saved == [(3, 0, 1), (6, 0, 1)]   # every 3rd evaluation (and the last)
    assert _names(d) == ["ckpt_00006_000.npz"]   # only the newest kept: 2 and 3 removed
    assert _rows(d) == _rows(reference)   # checkpoints change nothing in the results
    assert {k: json.loads((d / "config.json").read_text())[k] for k in ("keep_checkpoints", "checkpoint_every")} == \
        {"keep_checkpoints": 1, "checkpoint_every": 3}
    last = json.loads((d / "resumes.jsonl").read_text().splitlines()[-1])
    assert last["checkpoint"] == "ckpt_00002_000.npz" and last["changed"] == {"checkpoint_every": [2, 3],
                                                                              "keep_checkpoints": [10, 1]}


def test_resume_of_what_cannot_be_resumed_is_one_line_exit_2(reference, tmp_path, capsys):
    """--resume on a folder that is not a run, on a run with no checkpoint, and on a checkpoint of
    another configuration (the run's config.json says hidden 64, its checkpoints hold 32): exit 2,
    the documented line, nothing trained or written."""
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _exit_code("--resume", str(empty)) == 2
    assert capsys.readouterr().err.strip() == f"ucgr: error: cannot resume: no config.json in {empty}"
    assert list(empty.iterdir()) == []
    nock = _copy(reference, tmp_path / "nock", keep_until=4)
    shutil.rmtree(nock / "checkpoints")
    rows = (nock / "metrics.jsonl").read_text()
    assert _exit_code("--resume", str(nock)) == 2
    assert capsys.readouterr().err.strip() == f"ucgr: error: nothing to resume: no checkpoint in {nock / 'checkpoints'}"
    other = _copy(reference, tmp_path / "other", keep_until=4)
    config = json.loads((other / "config.json").read_text())
    assert config["hidden"] == 32
    (other / "config.json").write_text(json.dumps({**config, "hidden": 64}))
    assert _exit_code("--resume", str(other)) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"ucgr: error: checkpoint ckpt_00004_000\.npz does not fit this configuration \(an array "
                        r"of shape \([\d, ]+\) where \([\d, ]+\) is expected\)", err), err
    assert (nock / "metrics.jsonl").read_text() == rows == (other / "metrics.jsonl").read_text()
    assert not (other / "resumes.jsonl").exists() or "ckpt" not in (other / "resumes.jsonl").read_text()


def test_yaml_and_json_config_files(reference, tmp_path, monkeypatch):
    """--config FILE takes the flags' names (hyphens or underscores) and gives the run the flags give
    it; a flag typed on top of the file wins."""
    from ucgr.training import driver as runner

    want = {k: v for k, v in json.loads((reference / "config.json").read_text()).items()
            if k not in ("run_dir", "resolved")}
    got = []
    monkeypatch.setattr(runner, "run", lambda cfg, seeds, **kw: got.append({**cfg.to_dict(), "seeds": seeds}) or
                        runner.RunResult(run_dir=tmp_path, rows=[{"eval": 1, "easy/success": 0.0,
                                                                  "hard/success": 0.0}]))
    yaml_text = "# settings\n" + "".join(f"{k.replace('_', '-')}: {v}\n" for k, v in SIG.items())
    json_text = json.dumps({**SIG, "steps": 999, "num_evals": 3})
    for name, text, extra in (("c.yaml", yaml_text, []), ("c.yml", yaml_text, []),
                              ("c.json", json_text, ["--steps", str(SIG["steps"]), "--num-evals", "6"])):
        (tmp_path / name).write_text(text)
        _train("--config", str(tmp_path / name), *extra, "--run-dir", str(reference))
        assert {k: v for k, v in got.pop().items() if k != "run_dir"} == want, name


def test_chunks_cover_the_interval_in_near_equal_parts():
    """A prime interval (61 rounds, the ant at some budgets) is 10 chunks, not one 61-round chunk."""
    from ucgr.training.driver import chunk_bounds as _chunk_bounds

    for rounds in (1, 3, 10, 28, 61, 121, 1000):
        b = _chunk_bounds(rounds)
        sizes = np.diff(b)
        assert b[0] == 0 and b[-1] == rounds and len(sizes) == min(10, rounds)
        assert sizes.min() >= 1 and sizes.max() - sizes.min() <= 1, (rounds, b)


def test_resume_refuses_a_checkpoint_whose_steps_do_not_match_its_chunk(tiny_cfg, tmp_path):
    """A checkpoint whose chunk number (as written by a release that chunked differently) points at
    another round than its environment steps: a clear error, not a run resumed from the wrong round."""
    from ucgr.runs import checkpoint as ckpt
    from ucgr.errors import ConfigError

    cfg = tiny_cfg.replace(num_evals=2, steps=256 + 2 * 3 * 128, keep_checkpoints=10)
    d = tmp_path / "run"
    run(cfg, progress=False, run_dir=d)
    src = next(p for p in ckpt.all_checkpoints(d / "checkpoints") if p.name.startswith("ckpt_00001_000"))
    with np.load(src) as z:
        data = {k: z[k] for k in z.files}
    data["chunks"] = np.asarray(1)
    for p in ckpt.all_checkpoints(d / "checkpoints"):
        p.unlink()
    np.savez(d / "checkpoints" / "ckpt_00001_001.npz", **data)
    with pytest.raises(ConfigError, match="environment steps per seed"):
        run(cfg, progress=False, run_dir=d, resume=True)


# ------------------------------------------------------------------------------------------------
# a signal while compiling; the rest of a full disk (a curriculum frame, a quota, a checkpoint larger
# than the free space, the rows rewritten on a resume)

def _signal_while_compiling(monkeypatch, where: str):
    """SIGINT to this process (as Ctrl-C) at the first call of the run's compiled ``chunk`` (the call
    that compiles it: ``where="chunk"``) or as its pieces are made (``where="pieces"``), before any
    program has run. Returns the list of the calls that sent it."""
    from ucgr.training import trainer as train

    real_make, sent = train.make_train, []

    def make_train(cfg, *args):
        tr = real_make(cfg, *args)
        real_compiled = tr.compiled

        def compiled():
            pieces = real_compiled()
            if where == "pieces":
                sent.append("pieces")
                os.kill(os.getpid(), signal.SIGINT)
                return pieces

            def chunk(*a):
                if not sent:
                    sent.append("chunk")
                    os.kill(os.getpid(), signal.SIGINT)   # handled at once: the compilation below goes on
                return pieces.chunk(*a)

            return pieces._replace(chunk=chunk)

        tr.compiled = compiled
        return tr

    monkeypatch.setattr(train, "make_train", make_train)
    return sent


def test_a_signal_while_compiling_stops_before_training_and_the_run_starts_again(reference, tmp_path, monkeypatch,
                                                                                 capsys):
    """SIGINT while the first program compiles (a new run): exit 130 with `interrupted before training
    started`, nothing trained or saved, and the same command again runs it in full, to the rows of the
    run done in one go. On a resume, a signal before its first chunk leaves its checkpoint as it was."""
    d = tmp_path / "run"
    sent = _signal_while_compiling(monkeypatch, "chunk")
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 130
    assert sent == ["chunk"]
    assert capsys.readouterr().err.strip() == ("ucgr: interrupted before training started: nothing to save; run the "
                                              "same command again")
    assert not (d / "metrics.jsonl").exists() and not list(d.glob("checkpoints/*"))
    monkeypatch.undo()
    _train(*SIG_ARGS, "--run-dir", str(d))   # the same command: not refused as an earlier run
    assert _rows(d) == _rows(reference)

    r = _copy(reference, tmp_path / "resume", keep_until=2)
    before = {p.name: p.read_bytes() for p in (r / "checkpoints").iterdir()}
    rows_before = (r / "metrics.jsonl").read_bytes()
    _signal_while_compiling(monkeypatch, "pieces")
    assert _exit_code("--resume", str(r)) == 130
    assert capsys.readouterr().err.strip() == (f"ucgr: interrupted before training resumed; ckpt_00002_000.npz is "
                                              f"unchanged. Resume with: ucgr train --resume {r}")
    assert {p.name: p.read_bytes() for p in (r / "checkpoints").iterdir()} == before
    assert (r / "metrics.jsonl").read_bytes() == rows_before
    monkeypatch.undo()
    _train("--resume", str(r))
    assert _rows(r) == _rows(reference)


def test_disk_full_at_a_curriculum_frame_stops_with_one_line_and_resumes(reference, tmp_path, monkeypatch, capsys):
    """The frame of evaluation 3 cannot be written (half a file, then ENOSPC, as a full disk does to
    matplotlib's write): exit 4, one line naming the frame and its folder; the rows of evaluation 3
    are whole and the checkpoint of evaluation 2 kept; --resume redoes evaluation 3 and its frame."""
    import matplotlib.figure

    assert sorted(p.name for p in (reference / "curriculum").iterdir())[0] == "eval_001.png"   # this task draws them
    d = tmp_path / "run"
    real = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *a, **k):
        if str(fname).endswith("eval_003.png"):
            with open(fname, "wb") as f:
                f.write(b"\x89PNG\r\n\x1a\n cut short")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, fname, *a, **k)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert _disk_full_line(err, "the curriculum frame of evaluation 3 needs more space", d / "curriculum", 3, d), err
    assert _rows(d) == _rows(reference)[:3] and _names(d) == ["ckpt_00002_000.npz"]
    monkeypatch.undo()
    _train("--resume", str(d))
    assert _rows(d) == _rows(reference)
    frames = sorted(p.name for p in (d / "curriculum").iterdir())
    assert frames == sorted(p.name for p in (reference / "curriculum").iterdir())
    assert (d / "curriculum" / "eval_003.png").stat().st_size > 1000   # drawn again whole


def test_a_quota_stops_the_run_as_a_full_disk_does(reference, tmp_path, monkeypatch, capsys):
    """EDQUOT (a disk quota) at a checkpoint: the same exit code 4 and line as ENOSPC, the checkpoint
    before kept, no partial file."""
    d = tmp_path / "run"
    _fail_fsync(monkeypatch, "ckpt_00004_000.npz.tmp", errno_=errno.EDQUOT)
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 4
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert _disk_full_line(err, r"checkpoint ckpt_00004_000\.npz", d / "checkpoints", 4, d), err
    assert _names(d) == ["ckpt_00002_000.npz"] and _rows(d) == _rows(reference)[:4]


def test_a_checkpoint_larger_than_the_free_space_is_refused_before_a_byte_is_written(reference, tmp_path,
                                                                                     monkeypatch, capsys):
    """Once the checkpoint of evaluation 2 is written the disk has 1,000 bytes free: the checkpoint
    of evaluation 4 is refused before its file is opened (exit 4, the bytes it needed and the 1,000
    free), the one before kept."""
    import builtins
    import shutil as shutil_mod

    d = tmp_path / "run"
    real_usage, real_open, opened = shutil_mod.disk_usage, builtins.open, []

    def disk_usage(path):
        u = real_usage(path)
        if (d / "checkpoints" / "ckpt_00002_000.npz").exists():
            return type(u)(u.total, u.total - 1000, 1000)
        return u

    def spy_open(file, *a, **k):
        if str(file).endswith("ckpt_00004_000.npz.tmp"):
            opened.append(str(file))
        return real_open(file, *a, **k)

    monkeypatch.setattr(shutil_mod, "disk_usage", disk_usage)
    monkeypatch.setattr(builtins, "open", spy_open)
    assert _exit_code(*SIG_ARGS, "--run-dir", str(d)) == 4
    err = capsys.readouterr().err.strip()
    m = re.fullmatch(rf"ucgr: error: disk full: writing checkpoint ckpt_00004_000\.npz needs ([\d,]+) bytes \(.+\) "
                     rf"in {re.escape(str(d / 'checkpoints'))}, 1,000 bytes free; kept the last good checkpoint "
                     rf"ckpt_00002_000\.npz and 4 evaluation\(s\) of metrics rows; free space, then resume with: "
                     rf"ucgr train --resume {re.escape(str(d))}", err)
    assert m, err
    assert int(m.group(1).replace(",", "")) > 1000
    assert not opened, opened   # not a byte written
    assert _names(d) == ["ckpt_00002_000.npz"]


def test_a_full_disk_while_a_resume_rewrites_the_rows_loses_none(reference, tmp_path, monkeypatch, capsys):
    """A resume from the checkpoint of evaluation 2 rewrites the metrics files without the rows after
    it; when the disk is full then, both files are left exactly as they were (written beside and
    renamed over), exit 4 names the metrics files, and a later --resume equals the run in one go."""
    d = _copy(reference, tmp_path, keep_until=2)
    before = {n: (d / n).read_bytes() for n in ("metrics.csv", "metrics.jsonl")}
    seen = _fail_fsync(monkeypatch, "metrics.jsonl.tmp")
    assert _exit_code("--resume", str(d)) == 4
    assert seen
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert _disk_full_line(err, "the metrics files needs more space", d, 6, d), err
    assert {n: (d / n).read_bytes() for n in before} == before
    assert not list(d.glob("*.tmp"))
    monkeypatch.undo()
    _train("--resume", str(d))
    assert _rows(d) == _rows(reference)
