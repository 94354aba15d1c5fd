"""--log tensorboard: the event files hold every number of the metrics rows, per seed, over env steps,
and the curriculum frames as images; read back here with the event protocol itself."""

import struct

import pytest

pytest.importorskip("tensorboardX")


def _events(folder):
    """Every Event of the TFRecord event files in ``folder`` (length, crc, data, crc per record)."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        i = 0
        while i < len(data):
            (n,) = struct.unpack("<Q", data[i:i + 8])
            out.append(event_pb2.Event.FromString(data[i + 12:i + 12 + n]))
            i += 12 + n + 4
    return out


def test_tensorboard_scalars_equal_the_metrics_rows_and_frames_are_images(tiny_cfg, tmp_path):
    from ucgr.training.driver import run

    res = run(tiny_cfg.replace(log="tensorboard"), seeds=[0, 1], progress=False, run_dir=tmp_path / "r")
    for seed in (0, 1):
        events = _events(res.run_dir / "tensorboard" / f"seed{seed}")
        scalars = {(v.tag, e.step): v.simple_value for e in events for v in e.summary.value if v.HasField("simple_value")}
        images = [(v.tag, e.step, v.image) for e in events for v in e.summary.value if v.HasField("image")]
        rows = [r for r in res.rows if r["seed"] == seed]
        assert len(rows) == tiny_cfg.num_evals
        for r in rows:
            for k in ("easy/success", "hard/distance", "train/critic_loss", "curriculum/at_goal_share"):
                assert scalars[(k, r["env_steps"])] == pytest.approx(r[k], rel=1e-6, abs=1e-7)
        tags = {t for t, _ in scalars}
        assert tags >= {k for k in rows[0] if "/" in k}
        if seed == 0:   # the frames go with the first seed's run, one per evaluation
            assert [(t, s) for t, s, _ in images] == [("curriculum", r["env_steps"]) for r in rows]
            assert images[0][2].height > 100 and images[0][2].encoded_image_string[:4] == b"\x89PNG"
        else:
            assert not images


def test_no_log_writes_no_event_files(tiny_cfg, tmp_path):
    from ucgr.training.driver import run

    res = run(tiny_cfg, progress=False, run_dir=tmp_path / "r")
    assert not (res.run_dir / "tensorboard").exists()


def _wandb_records(path):
    """The protobuf Records of a .wandb file (LevelDB log format: 32 KiB blocks of records, each with a
    7-byte header: crc, length, type full/first/middle/last), after the file's 7-byte ':W&B' header."""
    from wandb.proto import wandb_internal_pb2

    data, i, block, buf = path.read_bytes(), 7, 32768, b""
    assert data[:4] == b":W&B"
    while i + 7 <= len(data):
        left = block - i % block
        if left < 7:
            i += left
            continue
        _, n, kind = struct.unpack("<IHB", data[i:i + 7])
        if kind == 0:
            i += left
            continue
        chunk, i = data[i + 7:i + 7 + n], i + 7 + n
        buf = chunk if kind in (1, 2) else buf + chunk
        if kind in (1, 4):
            rec = wandb_internal_pb2.Record()
            rec.ParseFromString(buf)
            yield rec


def test_wandb_offline_runs_hold_the_rows_frames_and_config(tiny_cfg, tmp_path, monkeypatch):
    import json
    import math

    pytest.importorskip("wandb")
    from ucgr.training.driver import run

    monkeypatch.delenv("WANDB_MODE", raising=False)   # offline is the default
    res = run(tiny_cfg.replace(log="wandb"), seeds=[0, 1], progress=False, run_dir=tmp_path / "myrun")
    files = sorted((res.run_dir / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 2
    for seed in (0, 1):
        (path,) = [f for f in files if f.name.endswith(f"-seed{seed}.wandb")]
        recs = list(_wandb_records(path))
        (meta,) = [r.run for r in recs if r.WhichOneof("record_type") == "run"]
        assert (meta.project, meta.run_group, meta.display_name) == ("ucgr", "myrun", f"myrun-seed{seed}")
        config = {c.key: json.loads(c.value_json) for c in meta.config.update}
        assert config["env"] == "pointmaze-u" and config["seed"] == seed and config["resolved"]["on_reach"] == "stay"
        history = [{"/".join(i.nested_key) or i.key: json.loads(i.value_json) for i in r.history.item}
                   for r in recs if r.WhichOneof("record_type") == "history"]
        rows = [r for r in res.rows if r["seed"] == seed]
        assert [h["_step"] for h in history] == [r["env_steps"] for r in rows]
        for h, r in zip(history, rows):
            for k in ("easy/success", "hard/distance", "train/critic_loss", "curriculum/score_visits_corr"):
                assert (math.isnan(h[k]) and math.isnan(r[k])) or h[k] == pytest.approx(r[k], rel=1e-6, abs=1e-7)
            # the frames go with the first seed's run, one per evaluation
            assert (h.get("curriculum/_type") == "image-file") == (seed == 0)
