"""The same wall contacts for the ant maze's spring step, computed for less.

Every geom of the ant that can touch a wall is a sphere (the four feet and the torso) and every
wall an axis-aligned box, so at each physics substep MJX tests 5 spheres against every wall box
with its general convex routine, and Brax's spring step then resolves every contact slot, touching
or not (29 on the U maze: 4 feet on the floor and 5 × 5 sphere–box pairs). Two changes, both
exact, applied only while the ant's step is traced (``stepper``):

- **sphere–box by the closest point**: the sphere's centre clamped to the box in the box's frame
  (from inside, the nearest face). The distance, contact point and normal are those of MJX's
  routine (``tests/test_antmaze.py`` compares them), at a fraction of its cost.
- **only the deepest contacts are resolved**: Brax's spring step gives no impulse at a contact whose
  distance is >= 0. A sphere smaller than half a cell overlaps at most the 4 cells around one grid
  vertex; with its centre in a free cell, at most 3 of them are walls, so it touches at most 3
  boxes (the boxes cover disjoint sets of cells). Keeping the ``feet + 3 × spheres`` deepest of
  the contacts (19 of U's 29) keeps every one that can act while no sphere's centre is inside a
  wall, i.e. no foot is 8 cm deep in one (the most seen in random rollouts: see docs/results.md).

With MJX or Brax versions whose internals differ from the ones pinned in requirements.lock, the
step falls back to their own contacts (the same physics, slower).
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp

_FEET = 4          # floor contacts: one per foot sphere (the torso does not touch the floor)
_SPHERES = 5       # the wall-touching spheres: four feet and the torso
_BOXES_PER_SPHERE = 3   # touched at once by a sphere whose centre is in a free cell


def sphere_box_contact(centre, radius, box_pos, box_mat, half):
    """One sphere against one box: (dist, point, normal). ``dist`` < 0 is penetration; the normal
    points from the sphere into the box and the point is midway between the two surfaces, as
    MJX's ``sphere_convex`` reports them."""
    p = box_mat.T @ (centre - box_pos)                    # the centre in the box's frame
    out = p - jnp.clip(p, -half, half)
    gap = jnp.linalg.norm(out)
    inside = gap < 1e-9
    depth = half - jnp.abs(p)                             # from inside: distance to each face pair
    axis = jnp.argmin(depth)
    face = jnp.zeros(3).at[axis].set(jnp.where(p[axis] >= 0, 1.0, -1.0))
    outward = jnp.where(inside, face, out / jnp.where(inside, 1.0, gap))   # box -> sphere, box frame
    dist = jnp.where(inside, -depth[axis], gap) - radius
    normal = -(box_mat @ outward)
    return dist, centre + normal * (radius + 0.5 * dist), normal


def _sphere_box_collider():
    """``sphere_box_contact`` in MJX's collision-function calling convention."""
    from mujoco.mjx._src import math as mjx_math

    def collide(m, d, key, geom):
        g1, g2 = geom.T                                   # MJX orders a pair sphere first
        dist, pos, n = jax.vmap(sphere_box_contact)(d.geom_xpos[g1], m.geom_size[g1, 0], d.geom_xpos[g2],
                                                    d.geom_xmat[g2], m.geom_size[g2])
        return dist, pos, jax.vmap(mjx_math.make_frame)(n)

    collide.ncon = 1
    return collide


def _deepest(get, k: int):
    """Brax's ``contact.get`` keeping only the ``k`` deepest contacts."""
    def culled(sys, x):
        c = get(sys, x)
        if c is None or c.dist.shape[0] <= k:
            return c
        idx = jax.lax.top_k(-c.dist, k)[1]
        n = c.dist.shape[0]
        return jax.tree_util.tree_map(lambda a: a[idx] if getattr(a, "ndim", 0) and a.shape[0] == n else a, c)
    return culled


@contextlib.contextmanager
def _patched():
    try:
        from brax import contact
        from mujoco.mjx._src import collision_driver
        from mujoco.mjx._src.types import GeomType
        table, key = collision_driver._COLLISION_FUNC, (GeomType.SPHERE, GeomType.BOX)
        old_fn, old_get = table[key], contact.get
    except (ImportError, AttributeError, KeyError):
        yield                                              # other internals: their own contacts
        return
    table[key] = _sphere_box_collider()
    contact.get = _deepest(old_get, _FEET + _BOXES_PER_SPHERE * _SPHERES)
    try:
        yield
    finally:
        table[key], contact.get = old_fn, old_get


def stepper(sys, pipe, fast: bool = True):
    """``step(pipeline_state, action)``: one physics substep of ``pipe`` (Brax's spring module),
    traced with the cheaper exact contacts when ``fast``."""
    def step(ps, action):
        if not fast:
            return pipe.step(sys, ps, action)
        with _patched():
            return pipe.step(sys, ps, action)
    return step
