"""Checkpoints of the whole training state, written atomically, and a run's final networks
(params.msgpack); signal handling for safe stops.

A checkpoint is the run's whole state (``ucgr.training.state.State``: the carry, with parameters,
optimiser states, temperature, replay buffer, environment states, goal-strategy state, keys and
counters, and the monitor beside it) as one .npz of its leaves, plus where the run stands
(evaluations done, chunks done in the current interval). It is written to a temporary file and
renamed, so a SIGKILL never leaves a half-written checkpoint behind. A checkpoint whose leaves are
not the state's (another configuration, or a version of the library whose state was laid out
otherwise) is refused with one line.

Stored compactly, and restored bit for bit:

- the replay buffer's time-indexed arrays (``obs``, ``action``, ``next_goal``, ``ep_id``) only up to
  its filled slots (the rest is zeros until the buffer is full, and is written back as zeros);
- an array whose values are all exactly 0 or 1 (flags, one-hot codes) as bits, and one whose values
  are all small integers (discrete actions, episode counters, goal cells) in the smallest integer
  type that holds them; each checked bit for bit before it is used (a ``-0.0`` or a NaN keeps the
  array as it is).

``format`` 2 records, per transformed leaf, its full shape and how it was stored (the ``meta``
entry, JSON); a checkpoint without it (format 1) holds every leaf whole and still loads.
"""

from __future__ import annotations

import errno as _errno
import json
import os
import signal
from pathlib import Path

import jax
import numpy as np

_PREFIX = "ckpt_"
FORMAT = 2
# The replay buffer's arrays indexed by time slot (axis: after the seed axes), trimmed to the filled part.
_BUFFER_TIME = (".buffer.obs", ".buffer.action", ".buffer.next_goal", ".buffer.ep_id")
# Arrays smaller than this are stored as they are (not worth a check).
_MIN_COMPACT = 4096
# Elements looked at first to decide whether a float array may be stored as small integers.
_SAMPLE = 1 << 16
# Bytes an .npz entry costs beyond its data (zip headers, .npy header): for the size estimate.
_ENTRY_OVERHEAD = 256
_SMALL_INTS = (np.uint8, np.int8, np.uint16, np.int16, np.uint32, np.int32)


class WriteError(OSError):
    """A checkpoint could not be written (no partial file is left behind); ``need`` bytes were to be
    written into ``folder``."""

    def __init__(self, err: int, strerror: str, path: Path, need: int):
        super().__init__(err, strerror)
        self.path, self.need, self.folder = Path(path), int(need), Path(path).parent


def checkpoint_name(evals: int, chunks: int) -> str:
    return f"{_PREFIX}{evals:05d}_{chunks:03d}.npz"


def all_checkpoints(ckdir: Path) -> list[Path]:
    return sorted(Path(ckdir).glob(f"{_PREFIX}*.npz")) if Path(ckdir).is_dir() else []


def latest(ckdir: Path) -> Path | None:
    found = all_checkpoints(ckdir)
    return found[-1] if found else None


def position(path: Path) -> tuple[int, int]:
    """(evaluations done, chunks done in the next interval) from a checkpoint's name."""
    e, q = Path(path).stem[len(_PREFIX):].split("_")
    return int(e), int(q)


# ------------------------------------------------------------------------------------------------
# compact storage

def _uint_view(x: np.ndarray) -> np.ndarray:
    """The bit patterns of ``x`` (same shape): compares -0.0 and 0.0, or two NaNs, as what they are."""
    if x.dtype == np.bool_:
        return x.view(np.uint8)
    return x.view({1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}[x.dtype.itemsize])


def _buffer(state):
    """The replay buffer of a run's state (``State``, whose ``carry`` holds it) or of a bare carry."""
    return getattr(getattr(state, "carry", state), "buffer", None)


def _is_buffer_time(path) -> bool:
    return jax.tree_util.keystr(path).endswith(_BUFFER_TIME)


def _buffer_fill(carry) -> int | None:
    """Filled time slots of the state's replay buffer (the most over seeds), None without one."""
    buf = _buffer(carry)
    if buf is None or not hasattr(buf, "count"):
        return None
    return int(np.max(np.asarray(jax.device_get(buf.count))))


def _time_axis(carry) -> int:
    return int(np.ndim(_buffer(carry).ptr))  # the seed axes come first


def _encode(x: np.ndarray, trim: tuple[int, int] | None):
    """(stored array, meta or None). ``trim``: (axis, filled) to keep only ``x[..filled..]`` along axis."""
    meta = {}
    if trim is not None:
        axis, filled = trim
        if filled < x.shape[axis]:
            lead = (slice(None),) * axis
            if not np.any(_uint_view(x)[lead + (slice(filled, None),)]):   # exactly zero: written back as zeros
                meta = {"shape": list(x.shape), "axis": axis, "filled": filled}
                x = x[lead + (slice(0, filled),)]
    stored, enc = _compact(x)
    if enc:
        meta = {**meta, "shape": meta.get("shape", list(x.shape)), "part": list(x.shape), **enc}
    return stored, (meta or None)


def _compact(x: np.ndarray):
    """(stored array, how) for an array stored in fewer bytes where that is exact: its values all 0 or 1
    as bits; all integers as the smallest integer type holding them. ``how`` is {} where neither
    applies."""
    if x.size < _MIN_COMPACT or x.dtype.kind not in "fiub":
        return x, {}
    u = _uint_view(x)
    zero, one = _uint_view(np.zeros(1, x.dtype))[0], _uint_view(np.ones(1, x.dtype))[0]
    binary = lambda v: np.all((v == zero) | (v == one))
    # (a quick look at a sample first, here and below: most arrays are neither)
    if x.dtype == np.bool_ or (binary(u.flat[:_SAMPLE]) and binary(u)):
        return np.packbits(u.astype(bool), axis=None), {"enc": "bits"}
    if x.dtype.itemsize == 1:
        return x, {}
    if x.dtype.kind == "f":
        s = x.flat[:_SAMPLE]
        with np.errstate(invalid="ignore"):
            if not np.all(s == np.round(s)):
                return x, {}
    lo, hi = x.min(), x.max()
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return x, {}
    for t in _SMALL_INTS:
        if np.dtype(t).itemsize >= x.dtype.itemsize:
            break
        info = np.iinfo(t)
        if info.min <= lo and hi <= info.max:
            small = x.astype(t)
            # bit for bit: a -0.0 or a fraction the sample missed keeps the array as it is
            if np.array_equal(_uint_view(small.astype(x.dtype)), u):
                return small, {"enc": "int"}
            break
    return x, {}


def _decode(stored: np.ndarray, meta: dict | None, dtype) -> np.ndarray:
    if meta is None:
        return stored
    part_shape = tuple(meta.get("part", stored.shape))
    enc = meta.get("enc")
    if enc == "bits":
        x = np.unpackbits(stored, count=int(np.prod(part_shape))).reshape(part_shape).astype(dtype)
    else:
        x = stored.astype(dtype)
    if "filled" in meta:
        full = np.zeros(tuple(meta["shape"]), dtype)
        index = [slice(None)] * full.ndim
        index[meta["axis"]] = slice(0, meta["filled"])
        full[tuple(index)] = x
        x = full
    return x


def encode(carry) -> tuple[dict, int]:
    """The .npz entries of a checkpoint of ``carry`` (without its position) and their bytes on disk."""
    flat, _ = jax.tree_util.tree_flatten_with_path(carry)
    fill = _buffer_fill(carry)
    axis = _time_axis(carry) if fill is not None else None
    entries, meta = {}, {}
    host = jax.device_get([leaf for _, leaf in flat])
    for i, ((path, _), x) in enumerate(zip(flat, host)):
        x = np.asarray(x)
        trim = (axis, fill) if fill is not None and _is_buffer_time(path) else None
        stored, m = _encode(x, trim)
        entries[f"leaf_{i:05d}"] = stored
        if m is not None:
            meta[f"leaf_{i:05d}"] = m
    entries["meta"] = np.asarray(json.dumps({"format": FORMAT, "leaves": meta}))
    nbytes = sum(a.nbytes + _ENTRY_OVERHEAD for a in entries.values()) + 2 * _ENTRY_OVERHEAD
    return entries, nbytes


def size_bound(like, filled: int | None = None) -> int:
    """Bytes a checkpoint of a carry shaped like ``like`` (ShapeDtypeStructs) takes at most when its
    replay buffer holds at most ``filled`` time slots (None: all)."""
    flat, _ = jax.tree_util.tree_flatten_with_path(like)
    total = 0
    for path, s in flat:
        shape = list(s.shape)
        if filled is not None and _is_buffer_time(path):
            axis = _time_axis(like)
            shape[axis] = min(shape[axis], filled)
        total += int(np.prod(shape)) * np.dtype(s.dtype).itemsize + _ENTRY_OVERHEAD
    return total + 4 * _ENTRY_OVERHEAD


# ------------------------------------------------------------------------------------------------
# writing and reading

def remove_partial(ckdir: Path) -> None:
    """Remove temporary files a killed write left behind (they are never complete checkpoints)."""
    if Path(ckdir).is_dir():
        for p in Path(ckdir).glob(f"{_PREFIX}*.npz.tmp"):
            p.unlink(missing_ok=True)


def save(ckdir: Path, carry, evals: int, chunks: int, keep: int, wall_time: float = 0.0) -> Path:
    """Write a checkpoint, then remove all but the newest ``keep``. On failure (a full disk, ...) raises
    WriteError and leaves the earlier checkpoints as they were, with no partial file. ``wall_time``:
    the run's seconds up to here, every start before this one included, so a resume counts on from it."""
    import shutil

    ckdir = Path(ckdir)
    ckdir.mkdir(parents=True, exist_ok=True)
    remove_partial(ckdir)
    path = ckdir / checkpoint_name(evals, chunks)
    entries, need = encode(carry)
    tmp = ckdir / (path.name + ".tmp")
    free = shutil.disk_usage(ckdir).free
    if free < need:   # refuse before filling the disk to the brim
        raise WriteError(_errno.ENOSPC, os.strerror(_errno.ENOSPC), path, need)
    try:
        with open(tmp, "wb") as f:
            np.savez(f, evals=evals, chunks=chunks, wall_time=wall_time, **entries)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise WriteError(e.errno or _errno.EIO, e.strerror or str(e), path, need) from e
    for old in all_checkpoints(ckdir)[:-keep]:
        old.unlink()
    return path


def _params(learner_state) -> dict:
    """What params.msgpack holds: every seed's networks and temperature."""
    return {"critic": learner_state.critic, "actor": learner_state.actor, "log_alpha": learner_state.log_alpha}


def save_params(path: Path, learner_state):
    """params.msgpack: every seed's networks and temperature (Flax bytes), written beside and renamed."""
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


def load_latest(ckdir: Path, like):
    """Restore the newest checkpoint into the structure of ``like`` (e.g. jax.eval_shape of init)."""
    from ucgr.errors import ConfigError

    path = latest(ckdir)
    if path is None:
        raise ConfigError(f"nothing to resume: no checkpoint in {ckdir}")
    treedef = jax.tree.structure(like)
    shapes = jax.tree.leaves(like)
    with np.load(path) as z:
        meta = json.loads(str(z["meta"][()]))["leaves"] if "meta" in z.files else {}
        names = sorted(k for k in z.files if k.startswith("leaf_"))
        if len(names) != len(shapes):
            raise ConfigError(f"checkpoint {path.name} does not fit this configuration (structure differs)")
        leaves = []
        for n, s in zip(names, shapes):
            x = _decode(z[n], meta.get(n), np.dtype(s.dtype))
            if x.shape != tuple(s.shape):
                raise ConfigError(f"checkpoint {path.name} does not fit this configuration "
                                  f"(an array of shape {x.shape} where {tuple(s.shape)} is expected)")
            leaves.append(jax.numpy.asarray(x, dtype=s.dtype))
        evals, chunks = int(z["evals"]), int(z["chunks"])
    return jax.tree.unflatten(treedef, leaves), evals, chunks, path


def saved_wall_time(path: Path) -> float | None:
    """The run's wall time when checkpoint ``path`` was written; None for one written before it was kept."""
    with np.load(path) as z:
        return float(z["wall_time"]) if "wall_time" in z.files else None


class StopOnSignal:
    """While active, SIGINT and SIGTERM only set ``requested``; the loop stops at a safe point. A
    second signal raises KeyboardInterrupt (stop at once, no checkpoint). A signal the process was
    started ignoring (a sweep's workers ignore SIGINT: their sweep stops them with SIGTERM) stays
    ignored."""

    NOTICE = b"ucgr: stopping at the next safe point (Ctrl-C again to stop at once)\n"

    def __init__(self):
        self.requested = False
        self.signals = 0
        self._old = {}

    @property
    def at_once(self) -> bool:
        """A second signal came: stop without a checkpoint (its KeyboardInterrupt may have been lost)."""
        return self.signals >= 2

    def _handler(self, signum, frame):
        self.signals += 1
        if self.requested:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True
        try:  # os.write, not print: safe wherever the main thread was interrupted
            os.write(2, self.NOTICE)
        except OSError:
            pass

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                if signal.getsignal(sig) == signal.SIG_IGN:
                    continue
                self._old[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def __exit__(self, *exc):
        for sig, h in self._old.items():
            signal.signal(sig, h)
        return False
