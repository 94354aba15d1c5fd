"""The paper's experiments as data: which tasks, goal spaces and methods, at which budget.

A suite is a grid (tasks × goal spaces × methods × seeds) and, per scale, the settings every one of
its cells shares. ``ucgr.sweep.plan.expand`` turns it into cells, applying the fairness rules (every
method shares every setting but the goal strategy; ``crl`` gets one cell per evaluation set it is
compared on, ``ucgr`` and ``mega`` one cell evaluated on both).

Scales:

- ``smoke``: every cell runs the minimum (random prefill, a couple of rounds of two updates, two
  evaluations) with the smallest networks, and compiles quickly (XLA's optimisations and its newer
  CPU emitters off, ``ucgr.training.cache.fast_compile_vars``): it checks that every cell of a suite builds,
  trains, evaluates and plots; its numbers mean nothing.
- ``cpu``: the default settings, with budgets sized so that a suite finishes on a 2-core machine in a
  few hours (pointmaze and navix; the ant suites at this scale are a short look, not a result).
- ``paper``: the paper's budgets and three seeds, for a GPU.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ucgr.config.settings import METHODS
from ucgr.envs.navix.registry import MAIN_TASKS as _NAVIX

SCALES = ("smoke", "cpu", "paper")

# The smallest settings that still run every piece of a cell (shared by every method).
SMOKE = dict(num_envs=16, unroll_length=8, updates_per_round=2, batch_size=32, hidden=32, layers=1,
             repr_dim=16, prefill_steps=256, buffer_size=4096, num_evals=2, eval_episodes=8,
             steps=256 + 2 * 128, mega_kde_samples=64, mega_candidates=8, ucgr_subset=4,
             mega_refit_every=1)


@dataclass(frozen=True)
class Scale:
    seeds: int
    settings: dict = field(default_factory=dict)        # shared by every cell
    steps: dict = field(default_factory=dict)           # task -> total env steps per seed (overrides)
    fast_compile: bool = False                          # quick compile (smoke only)
    jobs: int = 1                                       # cells trained at once (worker processes)
    note: str = ""


@dataclass(frozen=True)
class Suite:
    name: str
    figure: str
    tasks: tuple
    goals: tuple
    methods: tuple
    scales: dict
    description: str = ""

    def scale(self, name: str) -> Scale:
        return self.scales[name]


def _paper_ratio() -> dict:
    """The paper's update ratio (JaxGCRL's CRL: one update per 16 env steps) with JaxGCRL's 256
    environments, for every family (a GPU's sizes, not the CPU defaults)."""
    from ucgr.config.defaults import paper_updates_per_round
    from ucgr.config.settings import Config

    cfg = Config(num_envs=256)
    return dict(num_envs=cfg.num_envs, updates_per_round=paper_updates_per_round(cfg.steps_per_round))


# Every method, the baseline first (the order of a suite's cells).
_METHODS = ("crl", *(m for m in METHODS if m != "crl"))
_MAZES = ("u", "big", "hardest")


def _smoke(seeds=2, **extra):
    return Scale(seeds=seeds, settings={**SMOKE, **extra}, fast_compile=True, jobs=2,
                 note="minimum per cell: prefill 256 steps, 2 rounds of 2 updates, 2 evaluations of 8 episodes; "
                      "16 envs, 1 hidden layer of 32 units")


def _ant(goal):
    steps = {"antmaze-u": 50_000_000, "antmaze-big": 100_000_000, "antmaze-hardest": 100_000_000}
    return {
        "smoke": _smoke(),
        "cpu": Scale(seeds=3, settings=dict(num_evals=10), steps={t: 1_000_000 for t in steps},
                     note="a short look only: the ant is far slower than the point mass on a CPU"),
        "paper": Scale(seeds=3, settings=dict(num_evals=50, **_paper_ratio()), steps=steps,
                       note="3 seeds as in the paper; the paper's text states 50M steps reached on AntMaze-U, "
                            "not its total budget: 50M/100M/100M is our reading of its figures"),
    }


SUITES = {
    "pointmaze": Suite(
        "pointmaze", "CPU stand-in for Fig. 2 and 3", tuple(f"pointmaze-{m}" for m in _MAZES),
        ("substate", "full"), _METHODS,
        {
            "smoke": _smoke(),
            "cpu": Scale(seeds=8, settings=dict(num_evals=20),
                         note="8 seeds: the fewest that separate methods with intervals (ucgr.report.stats)",
                         steps={"pointmaze-u": 2_000_000, "pointmaze-big": 3_000_000, "pointmaze-hardest": 4_000_000}),
            "paper": Scale(seeds=3, settings=dict(num_evals=50, **_paper_ratio()),
                           steps={"pointmaze-u": 10_000_000, "pointmaze-big": 20_000_000,
                                  "pointmaze-hardest": 30_000_000}),
        },
        "point mass in the U, Big and Hardest mazes, substate and full goals, easy and hard evaluation"),
    "antmaze-substate": Suite(
        "antmaze-substate", "Fig. 2", tuple(f"antmaze-{m}" for m in _MAZES), ("substate",), _METHODS,
        _ant("substate"), "Brax ant in the U, Big and Hardest mazes, x-y goals"),
    "antmaze-full": Suite(
        "antmaze-full", "Fig. 3", tuple(f"antmaze-{m}" for m in _MAZES), ("full",), _METHODS,
        _ant("full"), "Brax ant in the U, Big and Hardest mazes, full-state goals"),
    "navix": Suite(
        "navix", "Fig. 4", _NAVIX, ("substate",), _METHODS,
        {
            "smoke": _smoke(),
            "cpu": Scale(seeds=8, settings=dict(num_evals=10),
                         note="8 seeds: the fewest that separate methods with intervals (ucgr.report.stats)",
                         steps={"navix-empty": 200_000, "navix-fourrooms": 300_000, "navix-doorkey": 300_000,
                                "navix-keycorridor-s3r2": 300_000, "navix-keycorridor-s3r3": 300_000}),
            "paper": Scale(seeds=3, settings=dict(num_evals=50, **_paper_ratio()), steps={t: 50_000_000 for t in _NAVIX},
                           note="3 seeds as in the paper; the paper does not state its Navix budget: 50M is ours"),
        },
        "the five Navix tasks of the paper, one evaluation goal each (easy = hard)"),
}


def get(name: str) -> Suite:
    from ucgr.errors import ConfigError, closest

    if name not in SUITES:
        raise ConfigError(f"unknown suite '{name}'{closest(name, SUITES)}; suites: {', '.join(SUITES)}")
    return SUITES[name]


def budgets_markdown() -> str:
    """The README's table of suites and budgets (one row a suite), generated from the definitions above.
    Every suite's ``smoke`` scale runs each cell for the minimum (see ``_smoke``)."""
    lines = ["| suite | paper | tasks, goal spaces | `cpu` scale | `paper` scale |", "|---|---|---|---|---|"]
    for s in SUITES.values():
        cols = []
        for scale in ("cpu", "paper"):
            sc = s.scales[scale]
            vals = sorted(set(sc.steps.values()))
            steps = (", ".join(f"{t.split('-', 1)[1]} {_m(v)}" for t, v in sc.steps.items()) if len(vals) > 1
                     else _m(vals[0]))
            other = ", ".join(f"{k}={v}" for k, v in sc.settings.items())
            cols.append(f"{sc.seeds} seeds; {steps}" + (f"; {other}" if other else ""))
        tasks = ", ".join(t.split("-", 1)[1] for t in s.tasks)
        lines.append(f"| `{s.name}` | {s.figure} | {tasks}; {', '.join(s.goals)} | {cols[0]} | {cols[1]} |")
    return "\n".join(lines)


def _m(v: int) -> str:
    return f"{v / 1e6:g}M" if v >= 1_000_000 else f"{v / 1e3:g}k"
