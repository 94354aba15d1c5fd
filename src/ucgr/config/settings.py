"""Every setting of a training run: its default, its help text and the range or choices it must lie in.

One frozen dataclass is the single source of truth: the command line builds one flag per field from
it, and configuration files use the same keys.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field, fields
from typing import Optional

from ucgr.config.defaults import family_default
from ucgr.envs import registry as _tasks
from ucgr.envs.spec import (ANT_PIPELINES, GOAL_SPACES, NAVIX_GOAL_INPUTS, NAVIX_GOALS,  # noqa: F401  (the
                           NAVIX_LAYOUT_DEFAULTS, NAVIX_LAYOUTS, NAVIX_OBS)  # tasks' choices)

METHODS = ("ucgr", "crl", "mega", "achieved")
ENERGIES = ("l2", "dot")
EVAL_SETS = ("easy", "hard")
UCGR_CANDIDATES = ("batch", "buffer", "final")
UCGR_ROWS = ("batch", "start")
SA_ENCODERS = ("concat", "heads")
ON_REACH = ("stay", "explore", "next")
LOGGERS = ("none", "tensorboard", "wandb")   # --log: live views beside the metrics files (ucgr.runs.loggers)


def _s(default, help, *, lo=None, hi=None, lo_open=False, choices=None, cli=True):
    """A setting: default, help text, and the range or choices it must lie in."""
    meta = {"help": help, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices, "cli": cli}
    return field(default=default, metadata=meta)


def _per_family(name: str) -> str:
    """'pointmaze 256, antmaze 256, navix 64': each family's default of a TaskSpec field (help texts)."""
    return ", ".join(f"{fam} {getattr(spec, name)}" for fam, spec in _tasks.families().items())


@dataclass(frozen=True)
class Config:
    # --- task -------------------------------------------------------------------------------
    env: str = _s("pointmaze-u", "task name (see `ucgr envs`)")
    goal: str = _s("substate", "goal space", choices=GOAL_SPACES)
    maze: Optional[str] = _s(None, "text file with your own maze layout (pointmaze-custom)")
    success_radius: float = _s(0.25, "point maze: success if x-y within this many cells", lo=0.0, lo_open=True)
    episode_length: int = _s(0, "time limit per episode in steps (0: the task's default)", lo=0)
    navix_obs: Optional[str] = _s(None, "Navix network input: what changes in the fixed layout, one-hot (compact); every "
                                  "cell one-hot (onehot; +player: and the player's cell); one-hot over the values the task's cells can take, "
                                  "walls of every draw left out (cells); the 7x7 cells ahead, as MiniGrid's agents see them, "
                                  "beside the player's cell and what it holds (view; cells+view: beside the cells map); "
                                  "the raw grid (scaled) (default: "
                                  "%s on a fixed map, %s on drawn ones)" % NAVIX_LAYOUT_DEFAULTS["navix_obs"], choices=NAVIX_OBS)
    navix_goal: Optional[str] = _s(None, "Navix sub-state goal: the player's cell, what it holds and each door's open "
                                   "flag, or the cell and what it holds (success never compares doors) (default: %s on a "
                                   "fixed map, %s on drawn ones)" % NAVIX_LAYOUT_DEFAULTS["navix_goal"], choices=NAVIX_GOALS)
    navix_layouts: Optional[str] = _s(None, "Navix: a new layout every episode, evaluated on layouts drawn from keys no "
                                      "training episode used (random), or the one of --layout-seed (fixed) "
                                      "(default: random)", choices=NAVIX_LAYOUTS)
    navix_goal_input: str = _s("raw", "Navix sub-state goal as the networks see it: its numbers (raw), the cell's "
                               "row and column one-hot and the rest as it is (onehot), or both (onehot+raw)",
                               choices=NAVIX_GOAL_INPUTS)
    pipeline: str = _s("spring", "antmaze: Brax physics pipeline", choices=ANT_PIPELINES)
    layout_seed: int = _s(0, "Navix, layouts fixed: the one layout, the one Navix's reset draws from PRNGKey(N)", lo=0)
    # --- run --------------------------------------------------------------------------------
    method: str = _s("ucgr", "goal-selection strategy", choices=METHODS)
    steps: int = _s(1_000_000, "total environment steps (all parallel envs together)", lo=1)
    seed: int = _s(0, "random seed", lo=0)
    num_envs: Optional[int] = _s(None, f"parallel training environments (default: {_per_family('num_envs')})",
                                 lo=1)
    unroll_length: int = _s(16, "environment steps per env between rounds of updates", lo=1)
    updates_per_round: Optional[int] = _s(None, "updates per round of num_envs x unroll_length env steps "
                                          f"(default: {_per_family('updates_per_round')})", lo=1)
    prefill_steps: int = _s(25_600, "environment steps of random actions before learning (Alg. 1, line 2)", lo=0)
    buffer_size: int = _s(1_000_000, "replay capacity in transitions (first in, first out)", lo=1)
    num_evals: int = _s(20, "evaluations during training (evenly spaced)", lo=1)
    eval_episodes: int = _s(128, "evaluation episodes per evaluation set", lo=1)
    eval_policy: Optional[str] = _s(None, "evaluation actions: the policy's mode, samples, or (discrete) argmax_a "
                                    "f(s, a, g) (default: greedy; discrete: sample, greedy beside it)",
                          choices=("greedy", "sample", "critic"))
    desired: str = _s("easy", "crl: the evaluation set it trains on", choices=EVAL_SETS)
    # --- contrastive RL ---------------------------------------------------------------------
    batch_size: int = _s(256, "critic/actor batch size (K)", lo=2)
    hidden: Optional[int] = _s(None, "hidden units per layer (default: 256; discrete: 128)", lo=1)
    layers: int = _s(2, "hidden layers per network", lo=1)
    repr_dim: int = _s(64, "representation size of phi(s,a) and psi(g)", lo=1)
    energy: str = _s("l2", "critic energy f = E(phi, psi): negative L2 distance or dot product", choices=ENERGIES)
    layer_norm: bool = _s(False, "layer normalisation in the encoders")
    sa_encoder: Optional[str] = _s(None, "phi(s, a): action concatenated to the state, or one output head per action "
                                   "(finite actions; default: concat; discrete: heads)",
                                   choices=SA_ENCODERS)
    critic_lr: Optional[float] = _s(None, "critic learning rate (default: 3e-4; discrete: 1e-3)", lo=0.0, lo_open=True)
    actor_lr: Optional[float] = _s(None, "actor learning rate (default: 3e-4; discrete: 1e-3)", lo=0.0, lo_open=True)
    alpha_lr: float = _s(3e-4, "entropy-temperature learning rate", lo=0.0, lo_open=True)
    gamma: Optional[float] = _s(None, "discount of the future-goal distribution (default: 0.99; discrete: 0.9)",
                                lo=0.0, hi=1.0, lo_open=True)
    infonce: Optional[str] = _s(None, "critic loss: InfoNCE over goals (eq. 5), or averaged with its transpose "
                                "(default: forward; discrete: symmetric)",
                                choices=("forward", "symmetric"))
    logsumexp_coef: float = _s(0.1, "coefficient of the squared-logsumexp regulariser", lo=0.0)
    target_entropy: Optional[float] = _s(None, "entropy target (default: -action_dim; discrete: 0.5 log(actions))")
    actor_random_goals: Optional[float] = _s(None, "fraction of the actor's batch given another row's goal "
                                             "(default: 0; discrete: 0.5)",
                                             lo=0.0, hi=1.0)
    discrete_actor: str = _s("expected", "discrete actor loss: E_pi[-f] - alpha H over the actions, or cross-entropy "
                             "to its minimiser softmax(f/alpha)", choices=("expected", "target"))
    explore_eps: Optional[float] = _s(None, "training actions: probability of a uniform random action (default: 0; "
                                      "discrete: 0.2)", lo=0.0, hi=1.0)
    actor_logit_cap: Optional[float] = _s(None, "discrete actor: logits capped as cap * tanh(logit / cap) (0: no cap; "
                                          "default: none; discrete: 4)", lo=0.0)
    alpha_init: Optional[float] = _s(None, "initial entropy temperature (default: 1.0; discrete: 0.05)", lo=0.0, lo_open=True)
    # --- curriculum, common to every method --------------------------------------------------
    on_reach: Optional[str] = _s(None, "once the commanded goal is reached: keep it to the episode's end (stay), add "
                                 "go_explore to the random-action probability per step spent at it (explore: "
                                 "Go-Explore, Pitis et al.), or command the strategy's next proposal at once (next) "
                                 f"(default: {_per_family('on_reach')})", choices=ON_REACH)
    go_explore: float = _s(0.1, "explore: random-action probability added per step at the commanded goal "
                           "(mrl's go_eexplore)", lo=0.0, hi=1.0)
    stagger: bool = _s(False, "first episodes of random lengths, so the envs' time limits (and goal choices) are "
                       "spread over time instead of all at once")
    # --- goal strategies --------------------------------------------------------------------
    ucgr_candidates: str = _s("batch", "ucgr: score the last critic batch's positives, a fresh buffer sample, or "
                              "as JaxGCRL's UCGRGoalProposal: the final goals of 100 sampled pairs' episodes, "
                              "scored by those pairs, one argmin for every env", choices=UCGR_CANDIDATES)
    ucgr_rows: str = _s("batch", "ucgr: the rows MinLSE's logsumexp runs over: the critic batch's state-action pairs "
                        "(eq. 8), or the task's start states with every (discrete) or uniform random actions "
                        "(docs/minlse.md)", choices=UCGR_ROWS)
    ucgr_subset: Optional[int] = _s(None, "ucgr: candidates each starting environment takes the argmin over (the "
                                    "batch size: every env commands the batch's single argmin g*) (default: "
                                    f"{_per_family('ucgr_subset')}, at most the batch size)", lo=1)
    mega_kde_samples: int = _s(500, "mega: achieved goals the KDE is fitted on (Pitis et al.: 10,000)", lo=2)
    mega_candidates: int = _s(500, "mega: fresh candidate achieved goals of each environment", lo=1)
    mega_bandwidth: float = _s(0.1, "mega: KDE bandwidth on standardised goals", lo=0.0, lo_open=True)
    mega_refit_every: Optional[int] = _s(None, "mega: refit the KDE and redraw the candidates every this many rounds "
                                         "(default: once per episode length)", lo=1)
    mega_q_cutoff: Optional[float] = _s(None, "mega: each env drops this fraction of its candidates, those the critic "
                                        "scores least reachable from the start (default: none; with "
                                        "mega_q_adaptive: the starting fraction)", lo=0.0, hi=1.0)
    mega_q_adaptive: bool = _s(False, "mega: adapt the cut-off fraction to the intrinsic success rate as Pitis et "
                               "al.'s code does: every 10 ended episodes, success <= 0.3 cuts a step more, >= 0.7 "
                               "a step less")
    mega_q_step: float = _s(0.1, "mega_q_adaptive: change of the cut-off fraction per adaptation", lo=0.0,
                            lo_open=True, hi=1.0)
    devices: int = _s(1, "local devices to shard environments and batches over (0: all)", lo=0)
    # --- output -----------------------------------------------------------------------------
    run_dir: Optional[str] = _s(None, "output directory (default: runs/<date>-<env>-<method>-s<seed>)")
    checkpoint_every: int = _s(1, "write a checkpoint every this many evaluations", lo=1)
    keep_checkpoints: int = _s(2, "checkpoints kept (oldest removed first)", lo=1)
    log: str = _s("none", "live view beside the metrics files: TensorBoard event files in RUN_DIR/tensorboard, or "
                  "Weights & Biases runs (offline in RUN_DIR/wandb unless WANDB_MODE=online); scalars over env "
                  "steps, curriculum frames as images", choices=LOGGERS)

    # ---------------------------------------------------------------------------------------
    def replace(self, **kw) -> "Config":
        return dataclasses.replace(self, **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    # Derived sizes: the loop is organised in rounds of `unroll_length` steps of every env.
    @property
    def n_envs(self) -> int:
        """``num_envs``, or the task family's default where it is unset (resolved or not)."""
        return self.num_envs if self.num_envs is not None else family_default("num_envs", self.env)

    @property
    def steps_per_round(self) -> int:
        return self.n_envs * self.unroll_length

    @property
    def rounds_per_eval(self) -> int:
        return max(1, (self.steps - self.prefill_steps) // (self.steps_per_round * self.num_evals))

    @property
    def prefill_rounds(self) -> int:
        return -(-self.prefill_steps // self.steps_per_round)  # ceil


SETTINGS = {f.name: f for f in fields(Config)}

# Cross-checks against the task registry (ucgr.envs.registry), which these choices come from.
if _tasks.find(SETTINGS["env"].default) is None:
    raise ImportError(f"the default task {SETTINGS['env'].default!r} is not in the task registry")
if SETTINGS["goal"].default not in GOAL_SPACES or SETTINGS["pipeline"].default not in ANT_PIPELINES:
    raise ImportError("the default goal space or ant pipeline is not one of the task registry's")
