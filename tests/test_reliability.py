"""Long runs survive: exact resume, SIGKILL, SIGINT, non-finite values."""

import json
import os
import signal
import subprocess
import sys
import time


from ucgr.runner import run

TIMING = {"wall_time", "steps_per_sec"}

TINY = ["--env", "pointmaze-u", "--method", "ucgr", "--num-envs", "16", "--unroll-length", "8",
        "--updates-per-round", "2", "--batch-size", "32", "--hidden", "32", "--repr-dim", "16",
        "--prefill-steps", "256", "--buffer-size", "4096", "--eval-episodes", "8", "--ucgr-subset", "4"]


def _rows(d):
    return [{k: v for k, v in json.loads(line).items() if k not in TIMING}
            for line in (d / "metrics.jsonl").read_text().splitlines()]


def _ucgr(args, **kw):
    return subprocess.run([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *args], capture_output=True,
                          text=True, **kw)


def test_resume_is_bit_exact(tiny_cfg, tmp_path):
    cfg = tiny_cfg.replace(method="mega", num_evals=4, steps=256 + 4 * 3 * 128, keep_checkpoints=10)
    run(cfg, progress=False, run_dir=tmp_path / "whole")
    # The same run stopped after its second checkpoint (evaluation 2) and resumed.
    part = tmp_path / "part"
    run(cfg.replace(num_evals=4), progress=False, run_dir=part)
    from ucgr import checkpoint as ckpt

    for p in ckpt.all_checkpoints(part / "checkpoints"):
        if not p.name.startswith("ckpt_00002"):
            p.unlink()
    res = run(cfg, progress=False, run_dir=part, resume=True)
    assert len(res.rows) == 4
    assert _rows(tmp_path / "whole") == _rows(part)


def test_sigkill_then_resume(tmp_path):
    d = tmp_path / "run"
    args = TINY + ["--steps", str(256 + 40 * 128 * 2), "--num-evals", "40", "--run-dir", str(d)]
    p = subprocess.Popen([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *args],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list((d / "checkpoints").glob("ckpt_0000[3-9]*.npz")):
        time.sleep(0.2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert list((d / "checkpoints").glob("*.npz")), "no checkpoint before the kill"
    # metrics files hold only whole rows
    for line in (d / "metrics.jsonl").read_text().splitlines():
        json.loads(line)
    lines = (d / "metrics.csv").read_text().splitlines()
    assert all(len(x.split(",")) == len(lines[0].split(",")) for x in lines)
    r = _ucgr(["--resume", str(d)], timeout=300)
    assert r.returncode == 0, r.stderr
    rows = _rows(d)
    assert [x["eval"] for x in rows] == list(range(1, 41))


def test_sigint_writes_checkpoint_and_says_how_to_resume(tmp_path):
    d = tmp_path / "run"
    args = TINY + ["--steps", str(256 + 200 * 128 * 2), "--num-evals", "200", "--run-dir", str(d)]
    p = subprocess.Popen([sys.executable, "-m", "ucgr.cli", "train", "--quiet", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (d / "metrics.jsonl").exists():
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "Resume with: ucgr train --resume" in err
    assert "Traceback" not in err
    assert list((d / "checkpoints").glob("*.npz"))


def test_non_finite_stops_with_exit_3_and_keeps_last_checkpoint(tmp_path):
    d = tmp_path / "run"
    args = TINY + ["--steps", str(256 + 6 * 128 * 2), "--num-evals", "6", "--run-dir", str(d)]
    r = _ucgr(args, env={**os.environ, "UCGR_TEST_POISON_EVAL": "4"}, timeout=300)
    assert r.returncode == 3, r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "non-finite" in err and "interval 4" in err, err
    assert "ckpt_00003_000" in err
    names = sorted(p.name for p in (d / "checkpoints").glob("*.npz"))
    assert names[-1] == "ckpt_00003_000.npz", names
    assert len(_rows(d)) == 3


def test_resume_refuses_changed_config(tmp_path, tiny_cfg):
    d = tmp_path / "run"
    run(tiny_cfg, progress=False, run_dir=d)
    r = _ucgr(["--resume", str(d), "--critic-lr", "0.001"])
    assert r.returncode == 2 and "--allow-change critic_lr" in r.stderr, r.stderr
