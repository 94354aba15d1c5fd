"""Ratios new / base of each rate of a paired bench (benchmarks/paired_bench.sh), pair by pair."""
import json
import sys
from pathlib import Path

KEYS = ("random_acting", "acting", "updates", "evaluate", "train/seeds=1", "matmul")


def main(out: Path):
    pairs = sorted(int(p.stem.split("-")[1]) for p in out.glob("new-*.json"))
    for m in json.loads((out / "new-1.json").read_text())["methods"]:
        for k in KEYS:
            got = [(json.loads((out / f"base-{i}.json").read_text())["methods"][m][k]["per_sec"],
                    json.loads((out / f"new-{i}.json").read_text())["methods"][m][k]["per_sec"]) for i in pairs]
            print(f"{m:5s} {k:14s} base {', '.join(f'{b:,.0f}' for b, _ in got):>24s}   new "
                  f"{', '.join(f'{n:,.0f}' for _, n in got):>24s}   new/base {', '.join(f'{n / b:.2f}' for b, n in got)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
