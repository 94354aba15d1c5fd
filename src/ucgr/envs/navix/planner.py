"""The planner of the scripted solutions that define each task's evaluation goal.

An abstract copy of the fixed map mirroring ``step``'s rules, searched leg by leg (Dijkstra over
cells and directions) to fetch the key, open the door and reach the goal or the ball (docs/navix.md).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from ucgr.envs.navix.registry import DIRS, DROP, FORWARD, LEFT, PICKUP, RIGHT, TOGGLE


@dataclass
class PlannerWorld:
    """Abstract copy of the map for planning, mirroring ``step``'s rules."""

    wall: np.ndarray
    doors: dict                   # (r, c) -> [locked: bool, open: bool, requires: int]
    key: Optional[tuple]          # key cell, None when held
    key_id: int
    ball: Optional[tuple]         # ball cell, None when held
    goal: Optional[tuple]
    pos: tuple
    dir: int
    hand: str = "nothing"         # "nothing" | "key" | "ball"
    actions: list = field(default_factory=list)

    def front(self, pos=None, d=None):
        pos = self.pos if pos is None else pos
        d = self.dir if d is None else d
        return (pos[0] + DIRS[d][0], pos[1] + DIRS[d][1])

    def blocked(self, cell):
        if self.wall[cell]:
            return True
        if cell == self.key or cell == self.ball:
            return True
        door = self.doors.get(cell)
        return door is not None and not door[1] and door[0]

    def free(self, cell):
        return (not self.wall[cell] and cell not in self.doors and cell != self.key
                and cell != self.ball and cell != self.goal)

    def apply(self, a):
        self.actions.append(int(a))
        f = self.front()
        if a == LEFT:
            self.dir = (self.dir + 3) % 4
        elif a == RIGHT:
            self.dir = (self.dir + 1) % 4
        elif a == FORWARD:
            door = self.doors.get(f)
            if not self.blocked(f) and not (door is not None and not door[1]):
                self.pos = f
        elif a == PICKUP and self.hand == "nothing":
            if f == self.key:
                self.key, self.hand = None, "key"
            elif f == self.ball:
                self.ball, self.hand = None, "ball"
        elif a == DROP and self.hand != "nothing" and self.free(f):
            if self.hand == "key":
                self.key = f
            else:
                self.ball = f
            self.hand = "nothing"
        elif a == TOGGLE and f in self.doors:
            door = self.doors[f]
            if not door[1] and (not door[0] or (self.hand == "key" and self.key_id == door[2])):
                door[0], door[1] = False, True

    def leg(self, target):
        """Shortest action sequence (turns, forwards, opening unlocked doors on the way) to a pose
        with ``target(pos, dir)``; applies it."""
        start = (self.pos, self.dir)
        dist = {start: 0}
        prev = {}
        heap = [(0, 0, start)]
        tie = 1
        goal_pose = None
        while heap:
            c, _, pose = heapq.heappop(heap)
            if c > dist[pose]:
                continue
            if target(*pose):
                goal_pose = pose
                break
            pos, d = pose
            f = self.front(pos, d)
            moves = [((pos, (d + 3) % 4), (LEFT,)), ((pos, (d + 1) % 4), (RIGHT,))]
            if not self.blocked(f):
                door = self.doors.get(f)
                moves.append(((f, d), (TOGGLE, FORWARD) if door is not None and not door[1]
                              else (FORWARD,)))
            for nxt, acts in moves:
                nc = c + len(acts)
                if nc < dist.get(nxt, 1 << 30):
                    dist[nxt], prev[nxt] = nc, (pose, acts)
                    heapq.heappush(heap, (nc, tie, nxt))
                    tie += 1
        if goal_pose is None:
            raise RuntimeError("Navix planner: target unreachable on this layout")
        seq = []
        pose = goal_pose
        while pose != start:
            pose, acts = prev[pose]
            seq[:0] = acts
        for a in seq:
            self.apply(a)

    def face(self, cell):
        self.leg(lambda pos, d: self.front(pos, d) == cell)

    def turn_to(self, d):
        delta = (d - self.dir) % 4
        for a in {0: (), 1: (RIGHT,), 2: (RIGHT, RIGHT), 3: (LEFT,)}[delta]:
            self.apply(a)


def plan_solution(world: PlannerWorld, family: str) -> list:
    """The scripted solution (see docs/navix.md); returns the action list."""
    locked = [c for c, d in world.doors.items() if d[0] and d[2] == world.key_id]
    if family in ("doorkey", "keycorridor"):
        world.face(world.key)
        world.apply(PICKUP)
        world.face(locked[0])
        world.apply(TOGGLE)
    if family == "keycorridor":
        target = world.ball
        world.face(target)
        facing = world.dir
        # drop the key on a free neighbour (fewest turns first), face the ball again, pick it up
        order = [(facing + k) % 4 for k in (1, 3, 2)]
        spot = next((d for d in order if world.free(world.front(d=d))), None)
        if spot is None:
            raise RuntimeError("Navix planner: nowhere to drop the key next to the ball")
        world.turn_to(spot)
        world.apply(DROP)
        world.turn_to(facing)
        world.apply(PICKUP)
    else:
        world.leg(lambda pos, d: pos == world.goal)
    return list(world.actions)
