"""Training throughput of crl, ucgr and mega at identical settings (printed figures, not a test).

    .venv/bin/python benchmarks/strategies.py [--env pointmaze-u] [--rounds 16] [--reps 5]

The same as ``ucgr bench --methods crl,ucgr,mega``: medians of timed calls after a compiling
warm-up, the methods' repetitions interleaved.
"""
import argparse
import json

from ucgr.bench import bench
from ucgr.config import Config

if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="pointmaze-u")
    p.add_argument("--rounds", type=int, default=16)
    p.add_argument("--reps", type=int, default=5)
    a = p.parse_args()
    res = bench(Config(env=a.env), ["crl", "ucgr", "mega"], [1], a.rounds, a.reps, parts=False)
    print(json.dumps({m: r["train/seeds=1"] for m, r in res["methods"].items()}))
