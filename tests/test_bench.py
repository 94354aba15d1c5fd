"""`ucgr bench` measures every part and writes its JSON (figures, not timings, are checked)."""

import json

import pytest

from ucgr import cli


def test_bench_writes_figures(tmp_path):
    out = tmp_path / "bench.json"
    cli.main(["bench", "--method", "crl", "--num-envs", "16", "--unroll-length", "8", "--updates-per-round", "2",
              "--batch-size", "32", "--hidden", "32", "--repr-dim", "16", "--prefill-steps", "256",
              "--buffer-size", "4096", "--eval-episodes", "8", "--steps", "1000000", "--seeds", "1,2",
              "--rounds", "2", "--reps", "2", "--out", str(out)])
    res = json.loads(out.read_text())
    r = res["methods"]["crl"]
    # What each part's rate counts per timed call: 2 rounds of 16 envs x 8 steps, 2 updates a round,
    # the seeds' steps together, an evaluation of 8 episodes per set and policy (70 steps each).
    per_call = {"acting": 2 * 16 * 8, "updates": 2 * 2, "train/seeds=1": 2 * 16 * 8, "train/seeds=2": 2 * 2 * 16 * 8,
                "evaluate": 2 * 1 * 8 * 70}
    for part, n in per_call.items():
        assert r[part]["reps"] == 2 and r[part]["compile_s"] > 0, part
        assert r[part]["per_sec"] * r[part]["median_s"] == pytest.approx(n), part
    assert r["updates"]["flops_each"] > 32 * 32 * 2   # at least the first layer's matmul of the batch
    # Each part's time alone per training round, from the timed rates: the parts are timed apart and a
    # round fuses them, so a share may exceed 1 (it did, 1.48, on a loaded machine).
    round_s = 16 * 8 / r["train/seeds=1"]["per_sec"]
    assert r["round_shares"]["updates"] == pytest.approx(2 / r["updates"]["per_sec"] / round_s)
    assert r["round_shares"]["acting"] == pytest.approx(16 * 8 / r["acting"]["per_sec"] / round_s)
    # the plain matmul at the update's first layer's shapes (batch 32, the network's input width, hidden 32):
    # 2 rounds x 2 updates of it per call, its rate in FLOP/s, and the update's rate as a share of it
    mm = r["matmul"]
    b, w, h = mm["batch_width_hidden"]
    assert (b, h) == (32, 32) and w >= 2
    assert mm["per_sec"] * mm["median_s"] == pytest.approx(2 * 2 * 4 * b * w * h)
    assert r["update_share_of_matmul_rate"] == pytest.approx(
        r["updates"]["flops_each"] * r["updates"]["per_sec"] / mm["per_sec"])
    assert res["memory"]["host_peak_rss_mib"] > 0
    assert r["env_steps_per_update"] == 16 * 8 / 2


def test_bench_compares_navix_codings_one_section_each(tmp_path, capsys):
    """``--codings onehot,cells``: one section per coding, ``method:coding``, the second's training
    throughput as a ratio of the first's; an unknown coding or one beside --navix-obs is refused."""
    pytest.importorskip("navix")
    out = tmp_path / "bench.json"
    small = ["--env", "navix-doorkey-5x5", "--method", "crl", "--num-envs", "8", "--unroll-length", "4",
             "--updates-per-round", "1", "--batch-size", "16", "--hidden", "16", "--repr-dim", "8",
             "--prefill-steps", "32", "--buffer-size", "512", "--eval-episodes", "2", "--no-parts",
             "--rounds", "1", "--reps", "1"]
    cli.main(["bench", *small, "--codings", "onehot,cells", "--out", str(out)])
    res = json.loads(out.read_text())["methods"]
    assert set(res) == {"crl:onehot", "crl:cells"}
    assert res["crl:onehot"]["navix_obs"] == "onehot" and res["crl:cells"]["navix_obs"] == "cells"
    assert res["crl:cells"]["ratio_to_first_coding"] == pytest.approx(
        res["crl:cells"]["train/seeds=1"]["per_sec"] / res["crl:onehot"]["train/seeds=1"]["per_sec"])
    for bad, needle in ((["--codings", "onehot,pixels"], "unknown coding 'pixels'"),
                        (["--codings", "cells", "--navix-obs", "onehot"], "leave --navix-obs out"),
                        (["--codings", "compact"], "compact")):
        with pytest.raises(SystemExit) as e:
            cli.main(["bench", *small, *bad])
        assert e.value.code == 2 and needle in capsys.readouterr().err, bad
