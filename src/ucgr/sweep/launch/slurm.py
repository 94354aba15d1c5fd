"""``--launcher slurm``: the cells as one SLURM job array through submitit (``cluster='local'``: its
local executor, the same jobs as subprocesses of this machine, for tests and trials without SLURM).
A job that is preempted or reaches ``--slurm-time`` gets SLURM's warning signal; submitit then
calls the job's ``checkpoint`` and requeues it, and the requeued job resumes its cell from the
cell's last checkpoint (``run_cell_here``, the path of ``ucgr train --resume``). The warning only
asks the run to stop at its next chunk (``CellJob``); submitit's requeue comes after, from there."""

from __future__ import annotations

import logging
import os
import shutil
import signal
import time
from pathlib import Path

from ucgr.errors import ConfigError, Interrupted
from ucgr.sweep.launch.cell import run_cell_here
from ucgr.sweep.launch.progress import Board, wait_for

log = logging.getLogger(__name__)


def _import_submitit():
    try:
        import submitit   # an optional package: kept off the CLI's start-up
    except ImportError:
        raise ConfigError("--launcher slurm needs submitit: pip install -c requirements.lock -e \".[cluster]\"") from None
    return submitit


def warning_signal() -> int:
    """The signal submitit takes for SLURM's warning (``SUBMITIT_PREEMPT_SIGNAL``, default USR2)."""
    name = os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "USR2").upper()
    return getattr(signal, name if name.startswith("SIG") else "SIG" + name)


class CellJob:
    """A cell as a submitit job; checkpointable: requeued as the same call, which resumes the cell."""

    def __call__(self, cell_dict: dict, run_dir: str, fast: bool) -> dict:
        # submitit's handler of the warning requeues by raising SystemExit inside the handler, which
        # can land in a callback that swallows it (seen in an importlib weakref callback): the job
        # then runs on and is never requeued. While a run is on, the warning stops it as SIGTERM
        # does (the driver's flag: a checkpoint at the next chunk, then Interrupted), and submitit's
        # handler runs after that, from this frame; with no run on, submitit's handler runs at once.
        sig = warning_signal()
        requeue, no_run, warned = signal.getsignal(sig), signal.getsignal(signal.SIGTERM), []

        def on_warning(signum, frame):
            stop = signal.getsignal(signal.SIGTERM)   # the driver's StopOnSignal while a run is on
            if stop == no_run or not callable(stop):
                if callable(requeue):
                    requeue(signum, frame)
                return
            warned.append(signum)
            stop(signal.SIGTERM, frame)

        signal.signal(sig, on_warning)
        try:
            return run_cell_here(cell_dict, run_dir, fast)
        except Interrupted:
            if warned and callable(requeue):
                requeue(sig, None)   # checkpoint() below, then requeue: leaves the process
            raise
        finally:
            signal.signal(sig, requeue)

    def checkpoint(self, *args, **kwargs):
        # The training state is on disk already (the cell's checkpoints/): the same call resumes it.
        return _import_submitit().helpers.DelayedSubmission(self, *args, **kwargs)


class Slurm:
    name = "slurm"

    def __init__(self, partition: str | None = None, time_min: int = 24 * 60, cell_gpus: int = 0, cell_cpus: int = 1,
                 requeues: int = 3, fast: bool = False, progress: bool = True, cluster: str = "slurm"):
        self.partition, self.time_min, self.cell_gpus, self.cell_cpus = partition, time_min, cell_gpus, cell_cpus
        self.requeues, self.fast, self.progress, self.cluster = requeues, fast, progress, cluster
        self.jobs = {}

    def check(self, out: Path) -> None:
        _import_submitit()
        if self.cluster == "slurm" and shutil.which("sbatch") is None:
            raise ConfigError("--launcher slurm: no SLURM here (sbatch is not on PATH); run the sweep from a "
                              "SLURM login node")

    def executor(self, out: Path):
        submitit = _import_submitit()
        ex = submitit.AutoExecutor(folder=str(Path(out).resolve() / "submitit" / "%j"), cluster=self.cluster,
                                   max_num_timeout=self.requeues)
        params = dict(timeout_min=self.time_min, cpus_per_task=self.cell_cpus, name="ucgr-cell")
        if self.cell_gpus:
            params["gpus_per_node"] = self.cell_gpus
        if self.partition:
            params["slurm_partition"] = self.partition
        ex.update_parameters(**params)
        return ex

    def run(self, todo, out: Path, finished, status) -> None:
        ex = self.executor(out)
        job = CellJob()
        with ex.batch():   # one job array
            pairs = [(ex.submit(job, c.to_dict(), str(Path(out).resolve() / c.name), self.fast), c) for c, _ in todo]
        self.jobs = {c.name: j for j, c in pairs}
        for j, c in pairs:
            status.set(c.name, state="queued", job=str(j.job_id))
        log.info(f"submitted {len(pairs)} cells as {self.cluster} jobs {pairs[0][0].job_id.split('_')[0] if pairs else ''}")

        def ready(jobs):
            time.sleep(1.0)
            return [j for j in jobs if j.done()]

        wait_for(dict(pairs), ready, lambda j: j.result(), lambda j: j.cancel(check=False), out, finished, status,
                 Board(out, [c for _, c in pairs], on=self.progress), f"{self.cluster} jobs")

    def close(self):
        pass
