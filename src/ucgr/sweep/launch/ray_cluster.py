"""``--launcher ray``: each cell one Ray task with the resources it declares, on the cluster at
``--address`` (default: a local Ray started for the sweep). Cells write into OUT as they would here,
so on a cluster OUT must be a filesystem every worker shares; a worker that dies mid-cell is
retried (``--retries``) and its cell resumes from its last checkpoint (``run_cell_here``)."""

from __future__ import annotations

import logging
import os
import socket
from pathlib import Path

from ucgr.errors import ConfigError
from ucgr.sweep.launch.cell import run_cell_here
from ucgr.sweep.launch.progress import Board, wait_for

log = logging.getLogger(__name__)


def _import_ray():
    try:
        import ray   # an optional package, and a heavy one: kept off the CLI's start-up
    except ImportError:
        raise ConfigError("--launcher ray needs Ray: pip install -c requirements.lock -e \".[cluster]\"") from None
    return ray


def _answers(address: str, timeout: float = 5.0) -> bool:
    """Whether something listens at ``host:port`` (``ray://host:port`` too): checked before Ray is
    asked, whose own connection attempts take minutes to give up."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--address takes HOST:PORT (or ray://HOST:PORT, or auto); got '{address}'")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def _probe(out: str) -> str | None:
    """On a worker: None if it can write into ``out``, else why not."""
    try:
        os.makedirs(out, exist_ok=True)
        p = os.path.join(out, f".ucgr-probe-{os.getpid()}")
        with open(p, "w"):
            pass
        os.unlink(p)
        return None
    except OSError as e:
        return f"{socket.gethostname()}: {e.strerror or e}"


class Ray:
    name = "ray"

    def __init__(self, address: str | None = None, cell_cpus: float = 1, cell_gpus: float = 0, retries: int = 3,
                 fast: bool = False, progress: bool = True, num_cpus: int | None = None):
        self.address, self.cell_cpus, self.cell_gpus, self.retries = address, cell_cpus, cell_gpus, retries
        self.fast, self.progress, self.num_cpus = fast, progress, num_cpus
        self.ray = None

    def check(self, out: Path) -> None:
        """Before anything is submitted: Ray installed, the cluster answering, the resources a cell asks
        for present on it, OUT writable from a worker. Each refusal is one line (ConfigError)."""
        ray = _import_ray()
        if self.address and self.address != "auto" and not _answers(self.address):
            raise ConfigError(f"--address {self.address}: no Ray cluster answers there")
        if not ray.is_initialized():
            # Ray's start-up notes would bury the sweep's own lines; its errors still show.
            kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
            if self.address:
                ray.init(address=self.address, **kw)
            else:   # a local Ray for this sweep, as large as this machine (or num_cpus)
                ray.init(num_cpus=self.num_cpus, **kw)
        self.ray = ray
        have = ray.cluster_resources()
        for what, need in (("GPU", self.cell_gpus), ("CPU", self.cell_cpus)):
            if need and have.get(what, 0) < need:
                raise ConfigError(f"a cell asks for {need:g} {what}(s) (--cell-{what.lower()}s) but the Ray cluster has "
                                  f"{have.get(what, 0):g}")
        why = ray.get(ray.remote(num_cpus=0)(_probe).remote(str(Path(out).resolve())))
        if why:
            raise ConfigError(f"a Ray worker cannot write the sweep folder {out} ({why}); on a cluster OUT must be "
                              f"a filesystem every worker shares")

    def run(self, todo, out: Path, finished, status) -> None:
        ray = self.ray
        task = ray.remote(num_cpus=self.cell_cpus, num_gpus=self.cell_gpus, max_retries=self.retries,
                          retry_exceptions=False)(run_cell_here)
        refs = {}
        for c, _ in todo:
            refs[task.remote(c.to_dict(), str(Path(out).resolve() / c.name), self.fast)] = c
            status.set(c.name, state="queued")
        log.info(f"submitted {len(refs)} cells to Ray ({self.cell_cpus:g} CPU, {self.cell_gpus:g} GPU each)")
        wait_for(refs, lambda hs: ray.wait(hs, num_returns=1, timeout=2.0)[0], ray.get,
                 lambda r: ray.cancel(r, force=True), out, finished, status,
                 Board(out, [c for c, _ in todo], on=self.progress), "Ray")

    def close(self):
        if self.ray is not None and not self.address:
            self.ray.shutdown()
