"""The protocol every task implements.

A task is a bundle of pure JAX functions plus static facts (sizes, goal sets). The training loop
only ever talks to this protocol, so the point mass, the ant and Navix plug in the same way.
Auto-reset and time limits are the loop's job: a task's ``step`` never resets itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Optional

if TYPE_CHECKING:   # annotations only: importing the protocol loads no JAX
    import jax
    import numpy as np

EnvState = Any  # a pytree with at least a field ``obs`` (float32, shape (obs_dim,))


@dataclass(frozen=True)
class Task:
    name: str
    goal_space: str                 # "substate" or "full"
    obs_dim: int
    goal_dim: int
    action_dim: int                 # continuous: action size; discrete: number of actions
    discrete: bool
    episode_length: int             # time limit, in steps
    # reset(key) -> state; step(state, action) -> (state, terminated: bool)
    reset: Callable[[jax.Array], EnvState]
    step: Callable[[EnvState, jax.Array], tuple]
    # obs -> achieved goal (goal_dim,)
    goal_of: Callable[[jax.Array], jax.Array]
    # (obs, goal) -> bool / float ; distance is in the task's natural units (x-y or Manhattan)
    success: Callable[[jax.Array, jax.Array], jax.Array]
    distance: Callable[[jax.Array, jax.Array], jax.Array]
    # goal -> (x, y) in the layout's coordinates (for coverage and pictures)
    goal_xy: Callable[[jax.Array], jax.Array]
    # evaluation goal sets, each (n, goal_dim) float32: at least "easy" and "hard"
    eval_goals: dict = field(default_factory=dict)
    # optional: full-state distance for tasks whose goal is more than x-y
    full_distance: Optional[Callable[[jax.Array, jax.Array], jax.Array]] = None
    # optional maze layout (ucgr.envs.layouts.Layout) for coverage and pictures
    layout: Any = None
    cell_size: float = 1.0          # layout cell width in the goal's x-y units
    # (x, y) of the start, for "distance of commanded goals from the start"
    start_xy: Optional[np.ndarray] = None
    # a goal that a random start state maps to, with this goal space's own extra dims:
    # used to build picture grids (e.g. zero velocity for point-mass full goals)
    xy_to_goal: Optional[Callable[[jax.Array], jax.Array]] = None
    # optional: what the networks see. obs -> features (and goal -> features), e.g. the one-hot
    # coding of a symbolic grid; None feeds the observation (goal) as it is
    obs_features: Optional[Callable[[jax.Array], jax.Array]] = None
    goal_features: Optional[Callable[[jax.Array], jax.Array]] = None
    # optional: per-element levels such that obs * levels (goal * goal_levels) is always a whole
    # number in 0..255 (Navix's scaled symbolic grid); the replay buffer then stores uint8
    obs_levels: Optional[np.ndarray] = None
    goal_levels: Optional[np.ndarray] = None
    notes: str = ""
    # A task that is a distribution of layouts (Navix under navix_layouts=random): start state ->
    # that episode's evaluation goal (goal_dim,), jittable. It replaces ``eval_goals`` in evaluation
    # (run on layouts drawn from evaluation keys) and for crl; ``eval_goals`` then holds the goal of
    # one draw (pictures). None: a task whose evaluation goals are its fixed sets.
    episode_goal: Optional[Callable[[EnvState], jax.Array]] = None
    # with episode_goal: (state, goal) -> bool, whether the goal can be achieved in the state's layout
    # (curriculum/commanded_reachable); None: one layout, whose commanded goals all can
    reachable: Optional[Callable[[EnvState, jax.Array], jax.Array]] = None
    # with episode_goal: a start observation (numpy) -> the Layout of its episode's draw (pictures)
    layout_of: Optional[Callable[[np.ndarray], Any]] = None

    @property
    def drawn(self) -> bool:
        """Whether each episode runs on a layout of its own (``episode_goal`` is set)."""
        return self.episode_goal is not None

    def train_reset(self, key) -> EnvState:
        """A training episode's start: where layouts are drawn, on a layout of a training key."""
        return self.reset(layout_key(key, evaluation=False) if self.drawn else key)

    def eval_reset(self, key) -> EnvState:
        """An evaluation episode's start: where layouts are drawn, on a layout no training reset draws."""
        return self.reset(layout_key(key, evaluation=True) if self.drawn else key)


def layout_key(key, evaluation: bool):
    """``key`` (..., 2) as the reset key of a task that draws a layout per episode: the low bit of
    its last word cleared for training, set for evaluation. The two sets of keys are disjoint, so
    no evaluation episode's layout is drawn from a key any training episode used."""
    import jax
    import jax.numpy as jnp

    typed = jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key)
    data = jax.random.key_data(key) if typed else key
    word = data[..., -1]
    word = word | jnp.uint32(1) if evaluation else word & jnp.uint32(0xFFFFFFFE)
    data = data.at[..., -1].set(word)
    return jax.random.wrap_key_data(data) if typed else data
