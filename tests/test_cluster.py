"""Sweeps on a cluster, without one: a real local Ray instance and submitit's local executor run the
same 3-cell grid as the local launcher, leave the same folder, and survive a killed worker (Ray) and
a preempted job (submitit) by resuming the cell from its last checkpoint, rows equal to the digit."""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from ucgr import cli
from ucgr.sweep import plan as sw

pytest.importorskip("ray")
pytest.importorskip("submitit")
pytestmark = pytest.mark.cluster

# Four evaluations with a checkpoint after each: a fault after the first leaves three to redo.
TINY = dict(num_envs=16, unroll_length=8, updates_per_round=2, batch_size=32, hidden=32, layers=1, repr_dim=16,
            prefill_steps=256, buffer_size=4096, num_evals=4, eval_episodes=8, steps=256 + 4 * 128,
            mega_kde_samples=64, mega_candidates=8, ucgr_subset=4)
GRID = ["--env", "pointmaze-u", "--method", "crl,ucgr,mega", "--set", "desired=easy", "--seeds", "1",
        "--fast-compile", "--quiet", "--no-plot", *[a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]]
NAMES = ["pointmaze-u__substate__crl-easy", "pointmaze-u__substate__ucgr", "pointmaze-u__substate__mega"]
VICTIM = "pointmaze-u__substate__ucgr"


def _sweep(argv) -> str:
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        cli.main(["sweep", *argv])
    return text.getvalue()


def _rows(d: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(line).items() if k not in ("wall_time", "steps_per_sec")}
            for line in (d / "metrics.jsonl").read_text().splitlines()]


def _done(d: Path) -> dict:
    return {k: v for k, v in json.loads((d / sw.DONE).read_text()).items()
            if k not in ("wall_time", "time_to_first_update")}


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    """The grid with ``--launcher local --jobs 2``: the reference folder."""
    out = tmp_path_factory.mktemp("local") / "sw"
    t0 = time.perf_counter()
    _sweep([*GRID, "--jobs", "2", "--out", str(out)])
    return out, time.perf_counter() - t0


def _same_folder(out: Path, ref: Path):
    assert sorted(p.name for p in out.iterdir() if p.is_dir() and (p / "config.json").exists()) == sorted(NAMES)
    assert json.loads((out / "status.json").read_text())["counts"] == {"done": 3}
    assert json.loads((out / "sweep.json").read_text()) == json.loads((ref / "sweep.json").read_text())
    for name in NAMES:
        assert _done(out / name) == _done(ref / name), name
        assert _rows(out / name) == _rows(ref / name), name


def _when_checkpointed(d: Path, act, deadline: float = 900.0):
    """Runs ``act()`` in a thread as soon as ``d`` holds its first checkpoint; returns what it saw."""
    seen = {}

    def watch():
        t_end = time.time() + deadline
        while time.time() < t_end:
            if any((d / "checkpoints").glob("ckpt_*.npz")) and (d / "worker.json").is_file():
                seen["evals_then"] = len({r["eval"] for r in _rows(d)}) if (d / "metrics.jsonl").exists() else 0
                seen["acted"] = act()
                return
            time.sleep(0.01)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t, seen


def test_ray_runs_the_grid_as_local_does_and_a_killed_worker_resumes_its_cell(local_grid, tmp_path):
    ref, local_wall = local_grid
    out = tmp_path / "ray"

    def kill():
        pid = json.loads((out / VICTIM / "worker.json").read_text())["pid"]
        os.kill(pid, signal.SIGKILL)
        return pid

    watcher, seen = _when_checkpointed(out / VICTIM, kill)
    t0 = time.perf_counter()
    text = _sweep([*GRID, "--launcher", "ray", "--cell-cpus", "1", "--out", str(out)])
    ray_wall = time.perf_counter() - t0
    watcher.join(timeout=5)
    print(f"smoke grid, 3 cells: --launcher local --jobs 2 {local_wall:.0f} s, --launcher ray {ray_wall:.0f} s")
    assert "3 of 3 cells finished" in text and "0 failed" in text
    assert seen.get("acted"), "the victim's worker was never killed"
    assert seen["evals_then"] < TINY["num_evals"], "the victim had finished before its worker was killed"
    worker = json.loads((out / VICTIM / "worker.json").read_text())
    assert worker["attempt"] == 2 and worker["resumed"] and worker["pid"] != seen["acted"]
    resumes = [json.loads(line) for line in (out / VICTIM / "resumes.jsonl").read_text().splitlines()]
    assert len(resumes) == 1 and resumes[0]["eval"] >= 1
    _same_folder(out, ref)


def test_submitit_local_runs_the_grid_and_a_preempted_job_requeues_and_resumes(local_grid, tmp_path):
    from ucgr.sweep import launch

    ref, _ = local_grid
    out = tmp_path / "slurm"
    cells = sw.expand(["pointmaze-u"], ["crl", "ucgr", "mega"], ["substate"], 1, {**TINY, "desired": "easy"})
    assert [c.name for c in cells] == NAMES
    launcher = launch.make("slurm", slurm_cluster="local", fast=True, progress=False, slurm_time=30)

    def preempt():   # what SLURM sends a job's task before preempting it or at its time limit
        pid = json.loads((out / VICTIM / "worker.json").read_text())["pid"]
        os.kill(pid, signal.SIGUSR2)
        return pid

    watcher, seen = _when_checkpointed(out / VICTIM, preempt)
    sw.run_sweep(cells, out, fast=True, launcher=launcher, echo=lambda s: None)
    watcher.join(timeout=5)
    assert seen.get("acted") and seen["evals_then"] < TINY["num_evals"]
    worker = json.loads((out / VICTIM / "worker.json").read_text())
    assert worker["attempt"] == 2 and worker["resumed"] and worker["pid"] != seen["acted"]
    assert len((out / VICTIM / "resumes.jsonl").read_text().splitlines()) == 1
    _same_folder(out, ref)


def test_slurms_warning_stops_a_run_at_a_safe_point_and_requeues_after_it(monkeypatch):
    """SLURM's warning (USR2) during a run asks the run to stop (the driver's SIGTERM handler), and
    submitit's requeue runs once the run has left with Interrupted, not inside the signal handler,
    where its SystemExit can be swallowed by a callback; with no run on, submitit's handler runs at
    once, as without ucgr."""
    from ucgr.errors import Interrupted
    from ucgr.sweep.launch import slurm

    calls = []
    submitit_handler = lambda signum, frame: calls.append(("requeue", frame is None))   # noqa: E731
    bypass = lambda signum, frame: calls.append(("bypass",))                            # noqa: E731

    def a_run(*args):   # a run under the driver's StopOnSignal, warned by SLURM mid-way
        old = signal.signal(signal.SIGTERM, lambda signum, frame: calls.append(("stop", signum)))
        try:
            signal.raise_signal(signal.SIGUSR2)
            assert calls == [("stop", signal.SIGTERM)]   # the run is asked to stop, nothing requeued yet
            raise Interrupted("stopped at a safe point")
        finally:
            signal.signal(signal.SIGTERM, old)

    old_usr2 = signal.signal(signal.SIGUSR2, submitit_handler)
    old_term = signal.signal(signal.SIGTERM, bypass)
    try:
        monkeypatch.setattr(slurm, "run_cell_here", a_run)
        with pytest.raises(Interrupted):
            slurm.CellJob()({}, "unused", True)
        assert calls == [("stop", signal.SIGTERM), ("requeue", True)]
        assert signal.getsignal(signal.SIGUSR2) is submitit_handler   # given back after the call

        calls.clear()
        def before_the_run(*args):
            signal.raise_signal(signal.SIGUSR2)
            return {"state": "done"}
        monkeypatch.setattr(slurm, "run_cell_here", before_the_run)
        assert slurm.CellJob()({}, "unused", True) == {"state": "done"}
        assert calls == [("requeue", False)]   # submitit's own handler, with the signal's frame
    finally:
        signal.signal(signal.SIGUSR2, old_usr2)
        signal.signal(signal.SIGTERM, old_term)


@pytest.mark.parametrize("argv,needle", [
    (["--launcher", "kubernetes"], "unknown launcher 'kubernetes'"),
    (["--launcher", "ray", "--address", "127.0.0.1:9"], "no Ray cluster answers"),
    (["--launcher", "ray", "--address", "nowhere"], "--address takes HOST:PORT"),
    (["--launcher", "ray", "--cell-gpus", "1"], "asks for 1 GPU(s)"),
    (["--launcher", "slurm"], "no SLURM here"),
], ids=["launcher", "address", "address-form", "gpus", "slurm"])
def test_bad_cluster_input_is_one_line_exit_2_and_nothing_submitted(capsys, tmp_path, argv, needle):
    import shutil

    if "slurm" in argv and shutil.which("sbatch"):
        pytest.skip("this machine has SLURM")
    out = tmp_path / "sw"
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", *GRID, "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert e.value.code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (out / "sweep.json").exists()
