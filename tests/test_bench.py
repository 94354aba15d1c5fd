"""`ucgr bench` measures every part and writes its JSON (figures, not timings, are checked)."""

import json

from ucgr import cli


def test_bench_writes_figures(tmp_path):
    out = tmp_path / "bench.json"
    cli.main(["bench", "--method", "crl", "--num-envs", "16", "--unroll-length", "8", "--updates-per-round", "2",
              "--batch-size", "32", "--hidden", "32", "--repr-dim", "16", "--prefill-steps", "256",
              "--buffer-size", "4096", "--eval-episodes", "8", "--steps", "1000000", "--seeds", "1,2",
              "--rounds", "2", "--reps", "2", "--out", str(out)])
    res = json.loads(out.read_text())
    r = res["methods"]["crl"]
    for part in ("acting", "updates", "evaluate", "train/seeds=1", "train/seeds=2"):
        assert r[part]["per_sec"] > 0 and r[part]["reps"] == 2 and r[part]["compile_s"] > 0, part
    assert res["memory"]["host_peak_rss_mib"] > 0
    assert r["env_steps_per_update"] == 16 * 8 / 2
