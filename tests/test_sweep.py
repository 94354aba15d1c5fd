"""Sweeps: the grid and its fairness rules, skip/resume/fail per cell, and the figures' statistics."""

import json

import numpy as np
import pytest

from ucgr import cli, errors

from ucgr.sweep import suites
from ucgr.sweep import plan as sw
from ucgr.errors import ConfigError

TINY = dict(num_envs=16, unroll_length=8, updates_per_round=2, batch_size=32, hidden=32, layers=1, repr_dim=16,
            prefill_steps=256, buffer_size=4096, num_evals=2, eval_episodes=8, steps=256 + 2 * 128,
            mega_kde_samples=64, mega_candidates=8, ucgr_subset=4)



@pytest.fixture(scope="module", autouse=True)
def cache_every_program():
    """This module's runs compile the same few programs again and again: keep even the quick ones
    (under the command line's 1 s) in the session's compilation cache."""
    import jax

    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    yield
    jax.config.update("jax_persistent_cache_min_compile_time_secs", old)


# ---------------------------------------------------------------------------------------------
# grid expansion and fairness (pure Python)

def _shared(cfg):
    d = cfg.to_dict()
    for k in ("method", "desired"):
        d.pop(k)
    return d


@pytest.mark.parametrize("scale", suites.SCALES)
def test_pointmaze_suite_is_fair(scale):
    cells, sc = sw.suite_cells("pointmaze", scale)
    assert len(cells) == 3 * 2 * 5  # layouts × goal spaces × (crl-easy, crl-hard, ucgr, mega, achieved)
    for env in suites.SUITES["pointmaze"].tasks:
        for goal in ("substate", "full"):
            group = [c for c in cells if c.cfg.env == env and c.cfg.goal == goal]
            kinds = sorted((c.cfg.method, c.cfg.desired if c.cfg.method == "crl" else "-") for c in group)
            assert kinds == [("achieved", "-"), ("crl", "easy"), ("crl", "hard"), ("mega", "-"), ("ucgr", "-")]
            # every setting but the goal strategy (method, crl's desired set) is shared
            assert all(_shared(c.cfg) == _shared(group[0].cfg) for c in group)
            assert all(c.seeds == list(range(sc.seeds)) for c in group)
            sets = {(c.cfg.method, c.cfg.desired if c.cfg.method == "crl" else "-"): c.eval_sets for c in group}
            assert sets[("crl", "easy")] == ("easy",) and sets[("crl", "hard")] == ("hard",)
            assert sets[("ucgr", "-")] == sets[("mega", "-")] == sets[("achieved", "-")] == ("easy", "hard")
    assert len({c.name for c in cells}) == len(cells)


def test_navix_suite_one_crl_cell_per_task():
    cells, _ = sw.suite_cells("navix", "smoke")
    assert len(cells) == 5 * 4
    for env in suites.SUITES["navix"].tasks:
        group = [c for c in cells if c.cfg.env == env]
        assert sorted(c.cfg.method for c in group) == ["achieved", "crl", "mega", "ucgr"]
        assert all(c.eval_sets == ("easy",) for c in group)
        assert all(_shared(c.cfg) == _shared(group[0].cfg) for c in group)


def test_antmaze_suites_listed_and_checked_only_when_the_task_exists(monkeypatch):
    """The ant suites are listed without checking their tasks; checked, they are built where the ant
    task exists (here: Brax is a dependency) and refused in one line where it does not."""
    from ucgr.envs import registry

    for name, goal in (("antmaze-substate", "substate"), ("antmaze-full", "full")):
        cells, _ = sw.suite_cells(name, "paper", check=False)
        assert len(cells) == 3 * 5 and {c.cfg.goal for c in cells} == {goal}
        checked, _ = sw.suite_cells(name, "smoke")
        assert [c.name for c in checked] == [c.name for c in sw.suite_cells(name, "smoke", check=False)[0]]
    real = registry.known
    monkeypatch.setattr(registry, "known", lambda env: not env.startswith("antmaze") and real(env))
    for name in ("antmaze-substate", "antmaze-full"):
        assert len(sw.suite_cells(name, "paper", check=False)[0]) == 15   # listed still
        with pytest.raises(ConfigError, match=r"^task antmaze-big is not available in this build "
                                              r"\(nor antmaze-hardest, antmaze-u\)$"):
            sw.suite_cells(name, "smoke")


def test_explicit_grid_and_set_lists():
    cells = sw.expand(["pointmaze-u"], ["crl", "ucgr"], ["substate"], 2, TINY, {"critic_lr": [1e-3, 3e-4]})
    assert len(cells) == 2 * 3
    assert {c.cfg.critic_lr for c in cells} == {1e-3, 3e-4}
    for lr in (1e-3, 3e-4):
        group = [c for c in cells if c.cfg.critic_lr == lr]
        assert all(_shared(c.cfg) == _shared(group[0].cfg) for c in group)
    with pytest.raises(ConfigError, match="set by the sweep"):
        sw.expand(["pointmaze-u"], ["crl"], grid={"method": ["crl", "ucgr"]})
    with pytest.raises(ConfigError, match="did you mean"):
        sw.expand(["pointmaze-u"], ["crl"], base={"critc_lr": 1e-3})
    with pytest.raises(ConfigError, match="cell pointmaze-u__substate__crl-easy: steps must be"):
        sw.expand(["pointmaze-u"], ["crl"], base={"steps": 0})


def test_suite_table_in_readme():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for line in suites.budgets_markdown().splitlines()[2:]:
        assert line in readme, f"README suites table is stale: {line}"


# ---------------------------------------------------------------------------------------------
# running: interrupt between cells, restart skips finished cells; a failed cell does not stop the rest

def _set_args(d):
    return [a for k, v in d.items() for a in ("--set", f"{k}={v}")]


def test_interrupted_sweep_restarts_and_skips_finished_cells(tmp_path, monkeypatch, capsys):
    from ucgr.training import driver as runner

    cells = sw.expand(["pointmaze-u"], ["crl", "ucgr"], ["substate"], 1, TINY, {"desired": ["easy"]})
    assert [c.name for c in cells] == ["pointmaze-u__substate__crl-easy", "pointmaze-u__substate__ucgr"]
    real, calls = runner.run, []

    def interrupt_second(cfg, **kw):
        calls.append(cfg.method)
        if len(calls) == 2:  # between cells: the first has finished, the second never starts
            raise KeyboardInterrupt
        return real(cfg, **kw)

    monkeypatch.setattr(runner, "run", interrupt_second)
    out = tmp_path / "sw"
    with pytest.raises(KeyboardInterrupt):
        sw.run_sweep(cells, out, fast=True, progress=False)
    assert (out / cells[0].name / sw.DONE).is_file() and not (out / cells[1].name / sw.DONE).is_file()
    status = json.loads((out / "status.json").read_text())["cells"]
    assert status[cells[0].name]["state"] == "done" and status[cells[1].name]["state"] == "interrupted"
    first_rows = (out / cells[0].name / "metrics.jsonl").read_text()

    # the same sweep from the command line: only the unfinished cell trains
    calls.clear()
    monkeypatch.setattr(runner, "run", lambda cfg, **kw: calls.append(cfg.method) or real(cfg, **kw))
    capsys.readouterr()
    cli.main(["sweep", "--env", "pointmaze-u", "--method", "crl,ucgr", "--seeds", "1", "--fast-compile", "--quiet",
              "--out", str(out), "--set", "desired=easy", *_set_args(TINY)])
    text = capsys.readouterr().out
    assert calls == ["ucgr"]
    assert f"skip {cells[0].name}: finished already" in text
    assert "1 finished already, 1 to run" in text
    assert (out / cells[0].name / "metrics.jsonl").read_text() == first_rows  # untouched
    for c in cells:
        for f in ("config.json", "metrics.csv", "metrics.jsonl", "summary.json", "params.msgpack", sw.DONE):
            assert (out / c.name / f).is_file(), (c.name, f)
    assert (out / "figures" / "success.png").is_file() and (out / "figures" / "final.md").is_file()
    status = json.loads((out / "status.json").read_text())
    assert status["counts"] == {"done": 2}


def _finished_run(cfg, seeds, run_dir):
    """What a fake ``runner.run`` returns for a cell that trained: its config.json and one row a seed."""
    from ucgr.training import driver as runner

    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.json").write_text(json.dumps({**cfg.to_dict(), "seeds": seeds}))
    rows = [{"seed": s, "eval": 1, "env_steps": 512, "easy/success": 0.5, "hard/success": 0.25} for s in seeds]
    return runner.RunResult(run_dir=run_dir, rows=rows, wall_time=1.0, env_steps=512)


def test_failed_cell_is_reported_and_the_others_run(tmp_path, monkeypatch, capsys):
    from ucgr.training import driver as runner

    def fake(cfg, seeds=None, run_dir=None, **kw):
        if cfg.method == "mega":
            raise errors.NonFiniteError("non-finite parameters during evaluation interval 1")
        return _finished_run(cfg, seeds, run_dir)

    monkeypatch.setattr(runner, "run", fake)
    cells = sw.expand(["pointmaze-u"], ["mega", "ucgr"], ["substate"], 2, TINY)
    with pytest.raises(sw.SweepFailed, match="1 of 2 cells failed: pointmaze-u__substate__mega"):
        sw.run_sweep(cells, tmp_path, progress=False)
    out = capsys.readouterr().out
    assert "FAILED pointmaze-u__substate__mega: NonFiniteError" in out
    assert (tmp_path / "pointmaze-u__substate__ucgr" / sw.DONE).is_file()
    assert "NonFiniteError" in (tmp_path / "pointmaze-u__substate__mega" / "error.txt").read_text()
    status = json.loads((tmp_path / "status.json").read_text())["cells"]
    assert status["pointmaze-u__substate__mega"]["state"] == "failed"
    # the command line: exit code 1 and one line naming the failed cell
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--env", "pointmaze-u", "--method", "mega,ucgr", "--seeds", "2", "--quiet", "--no-plot",
                  "--out", str(tmp_path), *_set_args(TINY)])
    assert e.value.code == 1
    assert "skip pointmaze-u__substate__ucgr: finished already" in capsys.readouterr().out


def test_changed_settings_refused_on_restart(tmp_path, monkeypatch):
    from ucgr.training import driver as runner

    d = tmp_path / "pointmaze-u__substate__ucgr"
    d.mkdir()
    cells = sw.expand(["pointmaze-u"], ["ucgr"], ["substate"], 1, TINY)
    (d / "config.json").write_text(json.dumps({**cells[0].cfg.replace(critic_lr=1.0).to_dict(), "seeds": [0]}))
    (d / sw.DONE).write_text("{}")
    monkeypatch.setattr(runner, "run", lambda *a, **k: pytest.fail("trained"))
    with pytest.raises(ConfigError, match="other settings"):
        sw.run_sweep(cells, tmp_path, progress=False)


# ---------------------------------------------------------------------------------------------
# figures: the plotted mean and band are numpy's mean and std over seeds

def _fake_run(root, name, method, desired, seeds, steps, rng, env="pointmaze-u", **settings):
    from ucgr.config import Config

    d = root / name
    d.mkdir(parents=True)
    cfg = Config(env=env, method=method, desired=desired, **settings)
    (d / "config.json").write_text(json.dumps({**cfg.to_dict(), "seeds": seeds}))
    vals = {}
    with open(d / "metrics.jsonl", "w") as f:
        for e, x in enumerate(steps, 1):
            for s in seeds:
                row = {"seed": s, "eval": e, "env_steps": x}
                for st in ("easy", "hard"):
                    for m in ("success", "maintenance", "distance"):
                        row[f"{st}/{m}"] = vals[(st, m, x, s)] = float(rng.uniform(0, 1 if m != "distance" else 5))
                f.write(json.dumps(row) + "\n")
    return vals


def test_plot_mean_and_std_match_numpy(tmp_path):
    from ucgr.report.cells import find_runs
    from ucgr.report.plots import draw_figure, report

    rng = np.random.default_rng(0)
    seeds, steps = [0, 1, 2], [1000, 2000, 3000, 4000]
    truth = {"ucgr": _fake_run(tmp_path, "u", "ucgr", "easy", seeds, steps, rng),
             "mega": _fake_run(tmp_path, "m", "mega", "easy", seeds, steps, rng),
             "crl-easy": _fake_run(tmp_path, "ce", "crl", "easy", seeds, steps, rng),
             "crl-hard": _fake_run(tmp_path, "ch", "crl", "hard", seeds, steps, rng)}
    runs = find_runs([tmp_path])
    assert len(runs) == 4
    for metric in ("success", "maintenance", "distance"):
        fig, ps = draw_figure(runs, metric)
        assert [p["eval_set"] for p in ps] == ["easy", "hard"]
        for p in ps:
            ax = p["ax"]
            labels = [ln.get_label() for ln in ax.lines]
            assert sorted(labels) == ["crl", "mega", "ucgr"]  # one curve per method, crl of the panel's own set
            # per series: the mean ± std band (clipped to [0, 1] for a rate), then the IQM's 95% interval
            bands, iqm_bands = ax.collections[0::2], ax.collections[1::2]
            assert len(bands) == len(iqm_bands) == len(ax.lines) == 3
            for line, band, iqm_band, s in zip(ax.lines, bands, iqm_bands, p["series"]):
                key = s["method"] if s["method"] != "crl" else f"crl-{p['eval_set']}"
                vals = np.array([[truth[key][(p["eval_set"], metric, x, sd)] for sd in seeds] for x in steps])
                np.testing.assert_allclose(line.get_xdata(), steps)
                np.testing.assert_allclose(line.get_ydata(), vals.mean(1), rtol=1e-12)
                lo, hi = vals.mean(1) - vals.std(1), vals.mean(1) + vals.std(1)
                if metric != "distance":
                    lo, hi = np.clip(lo, 0, 1), np.clip(hi, 0, 1)
                # the IQM's 95% percentile bootstrap interval, worked out by hand: the IQM of 3 seeds is
                # their mean, and a resample of all three the lowest (or the highest) seed has probability
                # 1/27 = 3.7% > 2.5%: the interval runs from the lowest seed to the highest
                ci = np.stack([vals.min(1), vals.max(1)], 1)
                for b, (want_lo, want_hi) in ((band, (lo, hi)), (iqm_band, (ci[:, 0], ci[:, 1]))):
                    verts = b.get_paths()[0].vertices
                    for x, a, c in zip(steps, want_lo, want_hi):
                        ys = verts[np.isclose(verts[:, 0], x), 1]
                        assert np.isclose(ys.min(), a) and np.isclose(ys.max(), c)
            assert ax.get_xlabel().startswith("environment steps") and ax.get_ylabel() and ax.get_title()
        assert fig.legends
        import matplotlib.pyplot as plt

        plt.close(fig)
    files = report([tmp_path], tmp_path / "fig", ["success"])
    assert all(f.is_file() for f in files)
    assert {f.name for f in files} == {"success.png", "success.pdf", "final.md", "final.csv"}
    import csv

    rows = list(csv.DictReader(open(tmp_path / "fig" / "final.csv")))
    assert len(rows) == 6  # easy: ucgr, mega, crl-easy; hard: ucgr, mega, crl-hard
    r = next(r for r in rows if r["eval_set"] == "hard" and r["method"] == "crl")
    final = np.array([truth["crl-hard"][("hard", "success", steps[-1], s)] for s in seeds])
    assert np.isclose(float(r["success_mean"]), final.mean(), rtol=1e-5)
    assert np.isclose(float(r["success_std"]), final.std(), rtol=1e-5)
    md = (tmp_path / "fig" / "final.md").read_text()
    assert f"{final.mean():.3f} ± {final.std():.3f}" in md


def test_first_seed_cells_pool_with_the_earlier_seeds_and_only_theirs(tmp_path):
    """--first-seed 3 plans seeds 3, 4, ... (the run's seed setting the first of them); the report
    pools run folders of one configuration on disjoint seeds into one cell (3 + 5 seeds: the 8 of a
    verdict), whatever their bookkeeping settings (checkpoints, log, run folder), and keeps apart a
    folder that differs in one setting of what was trained (steps, layouts, goal input, observation
    coding, a setting of the method's own) or shares a seed."""
    from ucgr.report.cells import final_metrics, find_runs

    cells = sw.expand(["navix-doorkey"], ["crl"], ["substate"], 5, {}, seed0=3)
    assert [c.seeds for c in cells] == [[3, 4, 5, 6, 7]] and cells[0].cfg.seed == 3
    from ucgr.config import Config

    first, later, final = [0, 1, 2], [3, 4, 5, 6, 7], {}

    def run(name, seeds, **settings):
        d = tmp_path / name
        d.mkdir()
        cfg = Config(env="navix-doorkey", method="crl", **settings)
        (d / "config.json").write_text(json.dumps({**cfg.to_dict(), "seeds": seeds}))
        with open(d / "metrics.jsonl", "w") as f:
            for sd in seeds:
                final[name, sd] = round(0.01 * sd + 0.001 * len(name), 6)
                f.write(json.dumps({"seed": sd, "eval": 1, "env_steps": 1000, **{
                    f"{st}/{m}": final[name, sd] for st in ("easy", "hard")
                    for m in ("success", "maintenance", "distance")}}) + "\n")

    run("a", first)
    run("b", later, checkpoint_every=5, keep_checkpoints=3, log="csv", run_dir="elsewhere")
    apart = {"steps": dict(steps=123_456), "layouts": dict(navix_layouts="fixed", navix_obs="onehot", navix_goal="cell+held"),
             "goal input": dict(navix_goal_input="onehot"), "obs coding": dict(navix_obs="scaled"),
             "crl's own": dict(critic_lr=3e-4)}
    for i, (name, kw) in enumerate(apart.items()):   # seeds of their own: pooled, they would add to a's
        run(name, [20 + 2 * i, 21 + 2 * i], **kw)
    run("overlap", [2, 3])   # seed 2 is in a: apart
    run("mega setting", [8, 9], mega_kde_samples=7)   # a MEGA setting does not concern crl: pooled
    runs = {r.path.name: r for r in find_runs([tmp_path])}
    assert sorted(runs) == sorted(["a", "steps", "layouts", "goal input", "obs coding", "crl's own", "overlap"])
    a = runs["a"]
    assert [p.name for p in a.pooled] == ["b", "mega setting"]
    assert sorted({row["seed"] for row in a.rows}) == list(range(10))
    for i, name in enumerate(apart):
        assert sorted({row["seed"] for row in runs[name].rows}) == [20 + 2 * i, 21 + 2 * i], name
        assert not runs[name].pooled, name
    row = next(r for r in final_metrics(list(runs.values())) if r["run"] == "a")
    assert row["pooled"] == "b mega setting"
    want = [final[n, sd] for n, seeds in (("a", first), ("b", later), ("mega setting", [8, 9])) for sd in seeds]
    assert sorted(float(v) for v in row["success_values"].split()) == pytest.approx(sorted(want))


def test_plot_command(tmp_path, capsys):
    rng = np.random.default_rng(1)
    _fake_run(tmp_path, "a", "ucgr", "easy", [0, 1], [10, 20], rng)
    _fake_run(tmp_path, "b", "crl", "easy", [0, 1], [10, 20], rng)
    cli.main(["plot", str(tmp_path), "--metric", "distance", "--eval-set", "easy", "--out", str(tmp_path / "o")])
    assert (tmp_path / "o" / "distance_easy.png").is_file() and (tmp_path / "o" / "distance_easy.pdf").is_file()
    cli.main(["plot", str(tmp_path / "a")])  # one run directory: its curves too, as before
    assert (tmp_path / "a" / "curves.png").is_file() and (tmp_path / "a" / "figures" / "success.png").is_file()
    with pytest.raises(SystemExit) as e:
        cli.main(["plot", str(tmp_path / "nothing")])
    assert e.value.code == 2


# ---------------------------------------------------------------------------------------------
# suites at the smoke scale: CI runs a part of each (every method, both goal spaces of one maze,
# one Navix task); the whole suites are `slow` (-m suite selects these checks alone)
SMOKE_PARTS = {"pointmaze": ["pointmaze-u"], "navix": ["navix-empty"]}   # the cheapest to compile of each


def _smoke_suite(tmp_path, suite, envs, capsys):
    import time

    from ucgr.report.cells import find_runs
    from ucgr.report.plots import draw_figure

    out = tmp_path / suite
    t0 = time.perf_counter()
    cli.main(["sweep", "--suite", suite, "--scale", "smoke", "--out", str(out), "--quiet"]
             + (["--env", ",".join(envs)] if envs else []))
    wall = time.perf_counter() - t0
    cells, _ = sw.suite_cells(suite, "smoke")
    cells = [c for c in cells if not envs or c.cfg.env in envs]
    for c in cells:
        assert (out / c.name / sw.DONE).is_file(), c.name
    for f in ("success.png", "success.pdf", "maintenance.png", "distance.png", "final.md", "final.csv"):
        assert (out / "figures" / f).is_file(), f
    fig, ps = draw_figure(find_runs([out]), "success")
    tasks = len(envs) if envs else {"pointmaze": 3, "navix": 5}[suite]
    assert len(ps) == tasks * {"pointmaze": 2 * 2, "navix": 1}[suite]
    for p in ps:
        assert sorted(ln.get_label() for ln in p["ax"].lines) == ["achieved", "crl", "mega", "ucgr"], p["title"]
    with capsys.disabled():
        print(f"\n{suite} smoke suite: {len(cells)} cells in {wall:.0f}s")


@pytest.mark.suite
@pytest.mark.parametrize("suite", ["pointmaze", "navix"])
def test_smoke_suite_part_runs_and_draws_its_figure(tmp_path, suite, capsys):
    _smoke_suite(tmp_path, suite, SMOKE_PARTS[suite], capsys)


@pytest.mark.suite
@pytest.mark.slow
@pytest.mark.parametrize("suite", ["pointmaze", "navix"])
def test_smoke_suite_runs_and_draws_its_figure(tmp_path, suite, capsys):
    _smoke_suite(tmp_path, suite, None, capsys)


def test_a_method_setting_is_a_variant_only_among_that_methods_runs(tmp_path):
    """A crl run made when MEGA's default differed is not labelled by MEGA's setting; two MEGA runs
    that differ in it are."""
    from ucgr.report.cells import find_runs, panels

    rng = np.random.default_rng(0)
    _fake_run(tmp_path, "c", "crl", "easy", [0], [1000], rng, mega_kde_samples=10_000)
    _fake_run(tmp_path, "m1", "mega", "easy", [0], [1000], rng, mega_kde_samples=500)
    _fake_run(tmp_path, "m2", "mega", "easy", [0], [1000], rng, mega_kde_samples=2000)
    easy = panels(find_runs([tmp_path]))[0]
    assert sorted(s["label"] for s in easy["series"]) == [
        "crl", "mega (mega_kde_samples=2000)", "mega (mega_kde_samples=500)"]


def test_how_a_run_was_evaluated_is_not_a_variant(tmp_path):
    """Runs that differ only in how they were measured (evaluations, episodes per evaluation) are one
    configuration in a figure; a setting that changes training still tells two apart."""
    from ucgr.report.cells import find_runs, panels

    rng = np.random.default_rng(0)
    _fake_run(tmp_path, "a", "mega", "easy", [0], [1000], rng, num_evals=10, eval_episodes=32)
    _fake_run(tmp_path, "b", "crl", "easy", [0], [1000], rng)
    _fake_run(tmp_path, "c", "crl", "easy", [0], [1000], rng, num_evals=4, gamma=0.9)
    easy = panels(find_runs([tmp_path]))[0]
    assert sorted(s["label"] for s in easy["series"]) == ["crl (gamma=0.9)", "crl (gamma=0.99)", "mega (gamma=0.99)"]


def test_a_setting_left_unset_is_the_variant_of_the_value_it_resolved_to(tmp_path):
    """Unset (the task's default) and set to the same value are one variant; an unset setting takes
    the value the run's own ``resolved`` block records; the block itself is not a setting."""
    from ucgr.report.cells import find_runs, panels

    rng = np.random.default_rng(0)
    _fake_run(tmp_path, "a", "ucgr", "easy", [0], [1000], rng)                      # on_reach unset: stay
    _fake_run(tmp_path, "b", "ucgr", "easy", [0], [1000], rng, on_reach="stay")
    _fake_run(tmp_path, "c", "ucgr", "easy", [0], [1000], rng)
    cfg = json.loads((tmp_path / "c" / "config.json").read_text())
    (tmp_path / "c" / "config.json").write_text(json.dumps({**cfg, "resolved": {"on_reach": "next"}}))
    easy = panels(find_runs([tmp_path]))[0]
    assert sorted(s["label"] for s in easy["series"]) == [
        "ucgr (on_reach=next)", "ucgr (on_reach=stay)", "ucgr (on_reach=stay)"]


def test_a_setting_added_later_counts_as_its_default(tmp_path):
    """A finished cell whose config.json predates a setting (so lacks its key) still matches."""
    import json

    from ucgr.sweep import plan as sw
    from ucgr.config import Config

    cfg = Config(env="pointmaze-u", method="crl")
    cell = sw.Cell(name="c", cfg=cfg, seeds=[0], eval_sets=("easy",))
    d = tmp_path / "c"
    d.mkdir()
    saved = {**cfg.to_dict(), "seeds": [0]}
    saved.pop("eval_policy")
    (d / "config.json").write_text(json.dumps(saved))
    assert sw._same(cell, d)
    saved["critic_lr"] = 1.0
    (d / "config.json").write_text(json.dumps(saved))
    assert not sw._same(cell, d)


def test_a_navix_run_before_the_action_heads_is_not_taken_for_a_new_one(tmp_path):
    """A Navix cell saved before --sa-encoder and --actor-random-goals existed trained with the
    concatenating encoder and no random actor goals: it is not a finished cell of today's defaults,
    and it loads as what it was. A point-maze one, whose behaviour did not change, still matches."""
    import json

    from ucgr.sweep import plan as sw
    from ucgr.config import Config
    from ucgr.runs.saved import saved_config

    for env, same in (("navix-empty", False), ("pointmaze-u", True)):
        cfg = Config(env=env, method="crl")
        cell = sw.Cell(name=env, cfg=cfg, seeds=[0], eval_sets=("easy",))
        d = tmp_path / env
        d.mkdir()
        saved = {**cfg.to_dict(), "seeds": [0]}
        saved.pop("sa_encoder")
        saved.pop("actor_random_goals")
        (d / "config.json").write_text(json.dumps(saved))
        assert sw._same(cell, d) is same, env
        old = saved_config(saved)
        assert (old.sa_encoder, old.actor_random_goals) == (("concat", 0.0) if env.startswith("navix") else (None, None))


# ---------------------------------------------------------------------------------------------
# reliability: cells in worker processes, a cell interrupted mid-run, a cell stopped by a full disk

_CELLS = ["--env", "pointmaze-u", "--set", "desired=easy", "--seeds", "1", "--fast-compile", "--quiet", "--no-plot"]


def _cell_rows(d):
    return [{k: v for k, v in json.loads(line).items() if k not in ("wall_time", "steps_per_sec")}
            for line in (d / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def two_jobs(tmp_path_factory):
    """`ucgr sweep --jobs 2`: the two cells of the tests above, each in its own worker process (the
    reference rows of the tests below). Returns (folder, what it printed)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("jobs") / "sw"
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        cli.main(["sweep", *_CELLS, "--method", "crl,ucgr", "--jobs", "2", "--out", str(out), *_set_args(TINY)])
    return out, text.getvalue()


def test_sweep_with_two_jobs(two_jobs):
    out, text = two_jobs
    assert "running in 2 worker processes" in text
    assert "2 of 2 cells finished" in text and "0 failed" in text
    assert json.loads((out / "status.json").read_text())["counts"] == {"done": 2}
    for name in ("pointmaze-u__substate__crl-easy", "pointmaze-u__substate__ucgr"):
        assert (out / name / sw.DONE).is_file()
        assert [r["eval"] for r in _cell_rows(out / name)] == [1, 2]


def _ctrl_c_after_first_row(monkeypatch, cell: str):
    """SIGINT to this process right after ``cell`` wrote its first metrics row (as Ctrl-C would)."""
    import os
    import signal
    import time

    from ucgr.runs import files as rundir

    real = rundir.MetricsWriter.write

    def write(self, rows):
        real(self, rows)
        if cell in str(self.jsonl_path) and rows[0]["eval"] == 1:
            stop = signal.getsignal(signal.SIGINT).__self__
            os.kill(os.getpid(), signal.SIGINT)
            deadline = time.time() + 10
            while not stop.requested and time.time() < deadline:
                time.sleep(0.001)

    monkeypatch.setattr(rundir.MetricsWriter, "write", write)


def test_sweep_cell_interrupted_mid_run_resumes_where_it_stopped(two_jobs, tmp_path, monkeypatch, capsys):
    from ucgr.runs import checkpoint as ckpt

    cells = sw.expand(["pointmaze-u"], ["ucgr"], ["substate"], 1, TINY)
    name = cells[0].name
    out = tmp_path / "sw"
    _ctrl_c_after_first_row(monkeypatch, name)
    with pytest.raises(errors.Interrupted, match=f"sweep interrupted during cell {name}"):
        sw.run_sweep(cells, out, fast=True, progress=False)
    assert json.loads((out / "status.json").read_text())["cells"][name]["state"] == "interrupted"
    last = ckpt.latest(out / name / "checkpoints")
    assert ckpt.position(last) == (1, 1), last   # written at the stop: after evaluation 1, in interval 2
    assert [r["eval"] for r in _cell_rows(out / name)] == [1]
    monkeypatch.undo()
    capsys.readouterr()
    sw.run_sweep(cells, out, fast=True, progress=False)
    text = capsys.readouterr().out
    assert f"[1/1] resume {name}" in text and f"resumed from {last.name}" in text
    assert _cell_rows(out / name) == _cell_rows(two_jobs[0] / name)


def test_disk_full_cell_is_stopped_not_failed_and_resumes(two_jobs, tmp_path, monkeypatch, capsys):
    import errno
    import os

    name = "pointmaze-u__substate__crl-easy"
    out = tmp_path / "sw"
    args = ["sweep", *_CELLS, "--method", "crl", "--out", str(out), *_set_args(TINY)]
    real_fsync = os.fsync

    def fsync(fd):   # the cell's last checkpoint: the disk is full
        if os.readlink(f"/proc/self/fd/{fd}").endswith(f"{name}/checkpoints/ckpt_00002_000.npz.tmp"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    if not os.path.isdir("/proc/self/fd"):
        pytest.skip("needs /proc/self/fd")
    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(SystemExit) as e:
        cli.main(args)
    assert e.value.code == 4
    got = capsys.readouterr()
    assert f"[1/1] stopped: disk full {name}: disk full: writing checkpoint ckpt_00002_000.npz needs" in got.out
    assert "FAILED" not in got.out
    assert got.err.strip() == (f"ucgr: error: sweep stopped: disk full during cell {name} (its last good checkpoint "
                               f"and metrics rows are kept); free space, then run the same ucgr sweep command again "
                               f"to resume it")
    status = json.loads((out / "status.json").read_text())["cells"][name]
    assert status["state"] == "stopped" and status["reason"] == "disk full"
    assert not (out / name / "error.txt").exists() and not (out / name / sw.DONE).exists()
    assert [p.name for p in (out / name / "checkpoints").iterdir()] == ["ckpt_00001_000.npz"]
    monkeypatch.undo()
    cli.main(args)
    assert f"[1/1] resume {name}" in capsys.readouterr().out
    assert (out / name / sw.DONE).is_file()
    assert _cell_rows(out / name) == _cell_rows(two_jobs[0] / name)


def _sweep_with_faults(out, **faults):
    """`ucgr sweep --jobs 2` of the two cells above in a subprocess, its own process group (a terminal's),
    with the faults of tests/hooks/sitecustomize.py placed in its workers."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    hooks = Path(__file__).parent / "hooks"
    env = {**os.environ, **faults, "PYTHONPATH": os.pathsep.join([str(hooks), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-m", "ucgr.cli", "sweep", *_CELLS, "--method", "crl,ucgr", "--jobs", "2",
                             "--out", str(out), *_set_args(TINY)], env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


CELLS2 = ("pointmaze-u__substate__crl-easy", "pointmaze-u__substate__ucgr")


# Slow (26 s beside the 25 s of its fixture: four worker processes started): CI keeps the in-process
# interrupt test above.
@pytest.mark.slow
def test_sweep_with_two_jobs_interrupted_then_resumed(two_jobs, tmp_path, capfd):
    """SIGINT to the sweep's process group (Ctrl-C at a terminal) while both cells are running: the
    workers write a checkpoint at their next safe point and stop, the sweep waits for them and exits
    130; the same sweep again resumes both cells from those checkpoints, to the rows of the sweep done
    in one go."""
    import os
    import signal
    import time

    from ucgr.runs import checkpoint as ckpt

    out = tmp_path / "sw"
    p = _sweep_with_faults(out, UCGR_TEST_HOLD="1")
    deadline = time.time() + 180
    while not all((out / c / "held").exists() for c in CELLS2):
        assert p.poll() is None, p.communicate()
        assert time.time() < deadline, "the cells did not both write their first row"
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    stdout, err = p.communicate(timeout=180)
    assert p.returncode == 130, (stdout, err)
    assert "Traceback" not in err and err.strip().endswith("ucgr: interrupted"), err
    assert "stopping: the running cells stop at their next safe point and write a checkpoint there" in stdout + err
    status = json.loads((out / "status.json").read_text())["cells"]
    last = {}
    for c in CELLS2:
        assert status[c]["state"] == "interrupted", status
        last[c] = ckpt.latest(out / c / "checkpoints")
        assert last[c] is not None and ckpt.position(last[c])[0] == 1, c   # written at the stop
        assert [r["eval"] for r in _cell_rows(out / c)] == [1]
    capfd.readouterr()
    cli.main(["sweep", *_CELLS, "--method", "crl,ucgr", "--jobs", "2", "--out", str(out), *_set_args(TINY)])
    text = capfd.readouterr().out   # the workers' lines too
    for c in CELLS2:
        assert f"resumed from {last[c].name}" in text, text
        assert _cell_rows(out / c) == _cell_rows(two_jobs[0] / c)


# Slow (23 s beside its fixture). Before the launcher ran its own worker processes it used a
# ProcessPoolExecutor, which a dead worker broke as a whole: both cells failed.
@pytest.mark.slow
def test_sweep_worker_that_dies_fails_its_cell_and_the_other_finishes(two_jobs, tmp_path):
    """A worker killed mid-cell (SIGKILL after its first row, as an out-of-memory kill): its cell is
    failed, the other cell finishes with the rows of the sweep done in one go, the sweep exits 1."""
    out = tmp_path / "sw"
    p = _sweep_with_faults(out, UCGR_TEST_DIE=CELLS2[0])
    stdout, err = p.communicate(timeout=300)
    assert p.returncode == 1, (stdout, err)
    assert f"1 of 2 cells failed: {CELLS2[0]}" in err, err
    status = json.loads((out / "status.json").read_text())["cells"]
    assert status[CELLS2[0]]["state"] == "failed" and status[CELLS2[1]]["state"] == "done", status
    assert "the worker process running this cell died (killed by SIGKILL)" in status[CELLS2[0]]["error"], status
    assert _cell_rows(out / CELLS2[1]) == _cell_rows(two_jobs[0] / CELLS2[1])


def test_a_full_disk_stops_the_sweep_and_the_cell_runs_again(tmp_path, monkeypatch, capsys):
    """The other cells would need the same disk: the sweep stops at the stopped cell (exit code 4),
    the cells after it stay pending, and started again it runs them all."""
    from ucgr.training import driver as runner

    calls = []

    def fake(cfg, seeds=None, run_dir=None, resume=False, **kw):
        calls.append((cfg.method, resume))
        if len(calls) == 1:
            raise errors.DiskFull("disk full: writing checkpoint ckpt_00001_000.npz needs 1,000 bytes")
        return _finished_run(cfg, seeds, run_dir)

    monkeypatch.setattr(runner, "run", fake)
    args = ["sweep", "--env", "pointmaze-u", "--method", "mega,ucgr", "--quiet", "--no-plot", "--out", str(tmp_path),
            *_set_args(TINY)]
    with pytest.raises(SystemExit) as e:
        cli.main(args)
    assert e.value.code == 4 and calls == [("mega", False)]
    status = json.loads((tmp_path / "status.json").read_text())["cells"]
    assert status["pointmaze-u__substate__mega"]["state"] == "stopped"
    assert status["pointmaze-u__substate__ucgr"]["state"] == "pending"
    cli.main(args)
    assert calls[1:] == [("mega", False), ("ucgr", False)]   # nothing to resume from: run again
    assert json.loads((tmp_path / "status.json").read_text())["counts"] == {"done": 2}
