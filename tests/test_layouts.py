import numpy as np
import pytest

from ucgr.envs.layouts import (
    BIG,
    BUILTIN,
    HARDEST,
    U,
    Layout,
    LayoutError,
    load_layout,
)


def test_builtin_registry():
    assert BUILTIN == {"u": U, "big": BIG, "hardest": HARDEST}
    assert (U.height, U.width) == (5, 5)
    assert (BIG.height, BIG.width) == (8, 8)
    assert (HARDEST.height, HARDEST.width) == (9, 12)


def test_builtin_grids_match_design():
    assert U.grid == ("#####", "#RGG#", "###G#", "#GGG#", "#####")
    assert BIG.grid[1] == "#RG##GG#" and BIG.grid[6] == "#GGG#GG#"
    assert HARDEST.grid[1] == "#RGGG#GGGGG#" and HARDEST.grid[7] == "#GG#GGG#GGG#"


@pytest.mark.parametrize("layout", [U, BIG, HARDEST], ids=lambda l: l.name)
def test_start_and_cells(layout):
    assert layout.start == (1, 1)
    assert layout.grid[1][1] == "R"
    walls = layout.walls
    assert walls.shape == (layout.height, layout.width) and walls.dtype == bool
    # border is all wall
    assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
    goals = layout.goal_cells
    assert goals == sorted(goals)
    assert all(layout.grid[i][j] == "G" for i, j in goals)
    assert layout.easy == goals
    n_g = sum(row.count("G") for row in layout.grid)
    assert len(goals) == n_g
    assert set(layout.free_cells) == set(goals) | {layout.start}
    assert not any(walls[c] for c in layout.free_cells)


@pytest.mark.parametrize("layout", [U, BIG, HARDEST], ids=lambda l: l.name)
def test_bfs(layout):
    d = layout.bfs_distance()
    assert d.shape == (layout.height, layout.width)
    assert d[layout.start] == 0
    assert (d[layout.walls] == -1).all()
    for c in layout.goal_cells:
        assert d[c] > 0
    # consistency: each reachable non-start cell has a neighbour one step closer
    for i, j in layout.free_cells:
        if (i, j) == layout.start:
            continue
        nb = [d[i + di, j + dj] for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))]
        assert d[i, j] - 1 in nb
        assert all(n == -1 or abs(n - d[i, j]) <= 1 for n in nb)
    assert layout.longest_goal_path() == max(d[c] for c in layout.goal_cells)
    d[0, 0] = 123  # a copy: does not corrupt the layout
    assert layout.bfs_distance()[0, 0] == -1


def test_bfs_known_values():
    assert U.bfs_distance()[3, 1] == 6
    assert U.longest_goal_path() == 6
    assert BIG.longest_goal_path() == 11
    assert HARDEST.longest_goal_path() == 15


def test_hard_sets_listed():
    assert U.hard == [(3, 1), (3, 2), (3, 3)]
    assert BIG.hard == [(1, 5), (1, 6), (2, 5), (2, 6), (5, 3), (5, 6), (6, 2), (6, 3),
                        (6, 5), (6, 6)]


def _check_rule(layout):
    d = layout.bfs_distance()
    thr = 0.6 * layout.longest_goal_path()
    hard = set(layout.hard)
    assert hard, "hard set must not be empty"
    assert hard <= set(layout.goal_cells)
    for c in layout.goal_cells:
        if c in hard:
            assert d[c] >= thr
        else:
            assert d[c] < thr


def test_hardest_hard_set_by_rule():
    _check_rule(HARDEST)
    assert HARDEST.hard == sorted(HARDEST.hard)
    assert len(HARDEST.hard) == 26  # of 45 G cells; longest path 15, threshold 9


def test_user_layout_follows_rule():
    lay = Layout.from_text("""
#######
#RGGGG#
#.###G#
#GGGGG#
#######
""", "snake")
    assert lay.start == (1, 1)
    assert (2, 1) not in lay.goal_cells and (2, 1) in lay.free_cells
    _check_rule(lay)


def test_coordinates():
    assert Layout.cell_center(3, 2, 1.0) == (3.0, 2.0)
    assert Layout.cell_center(3, 2, 4.0) == (12.0, 8.0)
    assert U.cell_of(3.4, 1.6, 1.0) == (3, 2)
    assert U.cell_of(11.0, 6.5, 4.0) == (3, 2)
    assert U.cell_of(-0.4, 0.3) == (0, 0)
    for i, j in BIG.free_cells:
        assert BIG.cell_of(*BIG.cell_center(i, j, 4.0), 4.0) == (i, j)


def test_cell_index_jax():
    import jax
    import jax.numpy as jnp

    xy = jnp.array([[3.4, 1.6], [0.0, 0.0], [-5.0, 2.0], [2.0, 99.0]])
    idx = jax.jit(lambda p: U.cell_index_jax(p, 1.0))(xy)
    assert idx.dtype == jnp.int32
    assert idx.tolist() == [3 * 5 + 2, 0, 0 * 5 + 2, 2 * 5 + 4]
    assert int(BIG.cell_index_jax(jnp.array([8.1, 20.3]), 4.0)) == 2 * 8 + 5


def test_from_text_ignores_blank_and_trailing_whitespace():
    lay = Layout.from_text("\n\n#####   \n#RGG#\t\n\n###G#\n#GGG#\n#####\n\n", "u2")
    assert lay.grid == U.grid
    assert lay.name == "u2"
    assert lay.hard == [c for c in lay.goal_cells
                        if lay.bfs_distance()[c] >= 0.6 * lay.longest_goal_path()]


BAD = {
    "two_r": ("#####\n#RGR#\n#####", ["exactly one", "found 2"]),
    "no_r": ("#####\n#GGG#\n#####", ["exactly one", "found 0"]),
    "no_g": ("#####\n#R..#\n#####", ["no goal"]),
    "open_border": ("#####\n#RGG.\n#####", ["border", "(1, 4)"]),
    "unreachable": ("######\n#RG#G#\n######", ["unreachable", "(1, 4)"]),
    "ragged": ("#####\n#RGG#\n####", ["ragged", "row 2"]),
    "bad_char": ("#####\n#RGx#\n#####", ["unknown character", "'x'", "(1, 3)"]),
    "empty": ("\n  \n", ["empty"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed(case):
    text, needles = BAD[case]
    with pytest.raises(LayoutError) as err:
        Layout.from_text(text, case)
    msg = str(err.value)
    assert "\n" not in msg
    assert case in msg  # names the layout
    for n in needles:
        assert n in msg, (n, msg)
    assert isinstance(err.value, ValueError)


def test_hard_override_must_be_goal_cells():
    with pytest.raises(LayoutError, match="not a 'G' cell"):
        Layout(name="x", grid=U.grid, hard_cells=((1, 1),))


def test_load_layout(tmp_path):
    p = tmp_path / "mymaze.txt"
    p.write_text(HARDEST.to_text() + "\n\n")
    lay = load_layout(p)
    assert lay.name == "mymaze"
    assert lay.grid == HARDEST.grid
    assert lay.hard == HARDEST.hard
    assert load_layout(str(p), name="other").name == "other"
    bad = tmp_path / "bad.txt"
    bad.write_text("#####\n#RGG#\n###G#\n#GGG.\n#####\n")
    with pytest.raises(LayoutError, match="border"):
        load_layout(bad)
    with pytest.raises(LayoutError, match="cannot read"):
        load_layout(tmp_path / "missing.txt")


def test_layout_hashable_and_frozen():
    assert hash(U) == hash(Layout(name="u", grid=U.grid, hard_cells=U.hard_cells))
    with pytest.raises(Exception):
        U.name = "v"
    assert isinstance(U.walls, np.ndarray)
