"""Command line: every bad input is one line on stderr and exit code 2, before any compilation."""

import subprocess
import sys

import pytest

from ucgr import cli


@pytest.fixture
def no_training(monkeypatch):
    import ucgr.training.driver

    def boom(*a, **k):
        raise AssertionError("training started on bad input")

    monkeypatch.setattr(ucgr.training.driver, "run", boom)


def _run(capsys, argv):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    err = capsys.readouterr().err
    return e.value.code, err


BAD = [
    (["train", "--env", "antmaze-xl"], "unknown task"),
    (["train", "--env", "pointmaz-u"], "did you mean"),
    (["train", "--method", "her"], "'ucgr', 'crl', 'mega', 'achieved'"),
    (["train", "--ucgr-rows", "goal"], "'batch', 'start'"),
    (["train", "--goal", "pixels"], "'substate', 'full'"),
    (["train", "--steps", "0"], "steps must be >= 1"),
    (["train", "--steps", "-5"], "steps must be >= 1"),
    (["train", "--batch-size", "0"], "batch_size must be >= 2"),
    (["train", "--num-envs", "0"], "num_envs must be >= 1"),
    (["train", "--gamma", "1.0"], "gamma must be < 1"),
    (["train", "--gamma", "0"], "gamma must be > 0"),
    (["train", "--critic-lr", "0"], "critic_lr must be > 0"),
    (["train", "--batch-size", "4096", "--buffer-size", "2048"], "larger than buffer_size"),
    (["train", "--steps", "1000"], "too few for"),
    (["train", "--energy", "cosine"], "'l2', 'dot'"),
    (["train", "--steps", "many"], "not a valid integer"),
    (["train", "--maze", "nowhere.txt"], "only for pointmaze-custom"),
    (["train", "--env", "pointmaze-custom"], "needs --maze"),
    (["train", "--env", "pointmaze-custom", "--maze", "/nonexistent/maze.txt"], "not found"),
    (["train", "--ucgr-subset", "1000"], "larger than the candidate batch"),
    (["train", "--success-radius", "0"], "success_radius must be > 0"),
    (["train", "--sa-encoder", "heads"], "needs a finite action set"),
    (["train", "--eval-policy", "critic"], "needs a finite action set"),
    (["train", "--actor-random-goals", "1.5"], "actor_random_goals must be <= 1"),
    (["train", "--infonce", "backward"], "'forward', 'symmetric'"),
    (["train", "--actor-logit-cap", "-1"], "actor_logit_cap must be >= 0"),
    (["train", "--env", "navix-empty", "--navix-obs", "pixels"], "'onehot', 'onehot+player', 'cells', 'view', 'cells+view', 'compact', 'scaled'"),
    (["train", "--on-reach", "leave"], "'stay', 'explore', 'next'"),
    (["train", "--go-explore", "1.5"], "go_explore must be <= 1"),
    (["train", "--layout-seed", "2"], "only for Navix"),
    (["train", "--bogus-flag", "1"], "No such option"),
    (["train", "--config", "/nonexistent.toml"], "config file not found"),
    (["curriculum", "/nonexistent-run"], "no curriculum frames"),
    (["sweep"], "ucgr sweep needs --suite NAME or --env TASK[,TASK...]"),
    (["sweep", "--suite", "nosuch"], "unknown suite 'nosuch'; suites: pointmaze, antmaze-substate, antmaze-full, navix"),
    (["sweep", "--env", "pointmaze-u", "--set", "critic_lr"], "--set takes KEY=V1,V2,...; got 'critic_lr'"),
    (["sweep", "--env", "pointmaze-u", "--set", "critc_lr=1e-3"], "--set: unknown setting 'critc_lr' (did you mean"),
]


@pytest.mark.parametrize("argv,needle", BAD, ids=[" ".join(a[:3]) for a, _ in BAD])
def test_bad_input_is_one_line_exit_2(capsys, no_training, argv, needle):
    code, err = _run(capsys, argv)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ucgr: error:")
    assert needle in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("argv,needle", [
    (["train", "--run-dir", "/proc/forbidden", "--steps", "200000", "--num-evals", "2"], "cannot write the run directory"),
    (["sweep", "--env", "pointmaze-u", "--method", "crl", "--out", "/proc/forbidden"], "cannot write the sweep folder"),
], ids=["train", "sweep"])
def test_an_unwritable_output_folder_is_one_line_exit_2_before_compiling(capsys, monkeypatch, argv, needle):
    import ucgr.training.trainer

    monkeypatch.setattr(ucgr.training.trainer, "make_train", lambda *a, **k: (_ for _ in ()).throw(AssertionError("compiled")))
    code, err = _run(capsys, argv)
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.parametrize("argv", [
    ["train", "--log", "tensorboard", "--run-dir"],
    ["sweep", "--env", "pointmaze-u", "--method", "crl", "--set", "log=tensorboard", "--out"],
], ids=["train", "sweep"])
def test_a_missing_logger_package_is_one_line_exit_2_and_leaves_no_folder(capsys, monkeypatch, tmp_path, argv):
    import ucgr.runs.loggers
    import ucgr.training.trainer

    monkeypatch.setattr(ucgr.runs.loggers, "find_spec", lambda name: None)   # as if tensorboardX were not installed
    monkeypatch.setattr(ucgr.training.trainer, "make_train", lambda *a, **k: (_ for _ in ()).throw(AssertionError("compiled")))
    code, err = _run(capsys, argv + [str(tmp_path / "r")])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "needs tensorboardX" in err, err
    assert not (tmp_path / "r").exists()


BAD_FILES = [
    ("x.toml", "learning_rate = 0.1\n", "unknown setting 'learning_rate'"),
    ("x.toml", "critc_lr = 0.1\n", "did you mean 'critic_lr'"),
    ("x.toml", "steps = 'lots'\n", "steps' must be int"),
    ("x.toml", "steps = [1, 2\n", "cannot parse"),
    ("x.yaml", "method: dqn\n", "method must be one of"),
    ("x.yaml", "- 1\n- 2\n", "must hold a mapping"),
    ("x.json", '{"num_envs": 0}', "num_envs must be >= 1"),
    ("x.ini", "a=1", "must be .toml"),
]


@pytest.mark.parametrize("name,text,needle", BAD_FILES)
def test_bad_config_file_is_one_line_exit_2(capsys, no_training, tmp_path, name, text, needle):
    p = tmp_path / name
    p.write_text(text)
    code, err = _run(capsys, ["train", "--config", str(p)])
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and needle in err, err


def test_bad_maze_file(capsys, no_training, tmp_path):
    p = tmp_path / "m.txt"
    p.write_text("#####\n#RG.#\n#.G.\n#####\n")
    code, err = _run(capsys, ["train", "--env", "pointmaze-custom", "--maze", str(p)])
    assert code == 2 and "bad maze" in err and len(err.strip().splitlines()) == 1


def test_config_file_and_flags_merge(tmp_path, monkeypatch):
    import ucgr.training.driver

    seen = {}

    class R:
        rows = [{"eval": 1, "easy/success": 0.0, "hard/success": 0.0}]
        env_steps, wall_time, compile_time, run_dir = 0, 0.0, 0.0, tmp_path

    monkeypatch.setattr(ucgr.training.driver, "run", lambda cfg, **kw: seen.setdefault("cfg", cfg) and R())
    p = tmp_path / "c.toml"
    p.write_text('method = "mega"\nbatch_size = 128\nnum_envs = 64\n')
    cli.main(["train", "--config", str(p), "--batch-size", "64"])
    cfg = seen["cfg"]
    assert (cfg.method, cfg.batch_size, cfg.num_envs) == ("mega", 64, 64)


def test_envs_lists_every_task():
    from ucgr.envs import registry as tasks

    out = subprocess.run([sys.executable, "-m", "ucgr.cli", "envs"], capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    listed = tasks.specs(listed_only=True)
    assert len(listed) >= 12    # 3 point mazes and your own, 3 ant mazes, 5 Navix tasks
    for spec in listed:
        assert any(line.split()[0] == spec.name for line in lines), spec.name
    assert "hard (26 goals)" in next(line for line in lines if line.startswith("pointmaze-hardest "))


def test_help_lists_settings_with_defaults():
    out = subprocess.run([sys.executable, "-m", "ucgr.cli", "train", "--help"], capture_output=True, text=True,
                         check=True).stdout
    for flag in ("--batch-size", "--logsumexp-coef", "--ucgr-subset", "--mega-bandwidth", "--energy"):
        assert flag in out
    # the batch size's own help line carries its default (click wraps long help onto further lines)
    lines = out.splitlines()
    i = next(i for i, l in enumerate(lines) if l.lstrip().startswith("--batch-size"))
    j = next(j for j in range(i + 1, len(lines)) if lines[j].lstrip().startswith("-"))
    assert "default: 256" in " ".join(lines[i:j])


def test_one_train_validates_and_resolves_its_settings_once(tmp_path, monkeypatch):
    """`ucgr train` checks its settings once (before compiling) and resolves them once (the
    trainer's); the runner, the trainer, the learner and the goal strategy are handed the result."""
    import sys

    from ucgr import config

    calls = {"validate": 0, "resolve": 0}
    for name in calls:
        real = getattr(config, name)

        def counted(*a, _real=real, _name=name, **k):
            calls[_name] += 1
            return _real(*a, **k)

        for mod in [m for n, m in list(sys.modules.items()) if n.startswith("ucgr") and m is not None]:
            if getattr(mod, name, None) is real:
                monkeypatch.setattr(mod, name, counted)
    cli.main(["train", "--quiet", "--env", "pointmaze-u", "--method", "ucgr", "--num-envs", "16",
              "--unroll-length", "8", "--updates-per-round", "2", "--batch-size", "32", "--hidden", "32",
              "--repr-dim", "16", "--prefill-steps", "256", "--buffer-size", "4096", "--eval-episodes", "8",
              "--ucgr-subset", "4", "--steps", "512", "--num-evals", "1", "--run-dir", str(tmp_path / "run")])
    assert calls == {"validate": 1, "resolve": 1}, calls
