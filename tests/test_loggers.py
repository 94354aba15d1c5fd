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
    from ucgr.runner import run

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
    from ucgr.runner import run

    res = run(tiny_cfg, progress=False, run_dir=tmp_path / "r")
    assert not (res.run_dir / "tensorboard").exists()
