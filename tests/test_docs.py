"""The README documents every setting with its current default, and the quick start stays true."""

from pathlib import Path

from ucgr.report.tables import settings_markdown

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_every_setting_and_default_in_the_settings_doc():
    doc = (ROOT / "docs" / "settings.md").read_text()
    for line in settings_markdown().splitlines()[2:]:
        assert line in doc, f"docs/settings.md is stale (run .ci/gen-docs): {line}"


def test_readme_is_short_enough_for_users():
    assert len(README) <= 12_000, f"README.md has {len(README)} characters; move detail to docs/"


def test_the_results_page_is_short_enough_to_follow():
    text = (ROOT / "docs" / "results.md").read_text()
    assert len(text) <= 15_000, f"docs/results.md has {len(text)} characters; move detail to docs/ablations.md"


def _anchor(title: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    import re

    t = re.sub(r"[^\w\- ]", "", title.strip().lower().replace("`", ""))
    return t.replace(" ", "-")


def test_every_link_in_readme_and_docs_resolves():
    import re

    pages = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
    for page in pages:
        text = page.read_text()
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+://", target):
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            assert dest.exists(), f"{page.relative_to(ROOT)} links to {target}, which is missing"
            if anchor and dest.suffix == ".md":
                heads = {_anchor(h) for h in re.findall(r"^#+ (.+)$", dest.read_text(), re.M)}
                assert anchor in heads, f"{page.relative_to(ROOT)} links to #{anchor}, no such heading in {path or page.name}"


def test_ci_runs_the_readme_test_command():
    ci = (Path(__file__).resolve().parents[1] / ".ci" / "run").read_text()
    cmd = ('python3 -m venv .venv && .venv/bin/pip install -c requirements.lock -e ".[test]" && '
           '.venv/bin/python -m pytest')
    assert cmd in README and cmd in ci


def test_the_lock_pins_every_requirement_within_its_range():
    """requirements.lock, which the README and CI install with, holds an exact version of every
    runtime and test requirement, inside pyproject.toml's range (an upper bound on each)."""
    import tomllib

    from packaging.requirements import Requirement

    root = Path(__file__).resolve().parents[1]
    lock = {}
    for line in (root / "requirements.lock").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, version = line.partition("==")
            lock[name.lower().replace("_", "-")] = version.strip()
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    reqs = project["dependencies"] + project["optional-dependencies"]["test"]
    for r in map(Requirement, reqs):
        name = r.name.lower()
        assert name in lock, f"{name} is not pinned in requirements.lock"
        assert lock[name] in r.specifier, f"requirements.lock has {name} {lock[name]}, outside {r.specifier}"
        assert any(s.operator in ("<", "<=", "==") for s in r.specifier), f"{name} has no upper bound"


def test_every_figure_the_docs_show_or_name_is_in_the_repository():
    """docs/results.md's images and the docs/figures/ folders it names exist and are tracked by git
    (an ignore rule once kept them out of the repository)."""
    import re
    import subprocess

    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "results.md").read_text()
    shown = [root / "docs" / p for p in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)]
    named = [p.rstrip("/") for p in re.findall(r"docs/figures/[\w./=*-]+", text)]
    assert shown, "docs/results.md shows no figure"
    for p in shown:
        assert p.exists(), f"docs/results.md shows {p.relative_to(root)}, which is missing"
    for p in named:   # a folder, or a pattern of them (a command's glob) that matches at least one
        assert list(root.glob(p)), f"docs/results.md refers to {p}, which matches nothing"
    if (root / ".git").exists():
        tracked = subprocess.run(["git", "-C", str(root), "ls-files", "docs/figures"], capture_output=True,
                                 text=True).stdout.split()
        for p in shown:
            assert str(p.relative_to(root)) in tracked, f"{p.relative_to(root)} is not tracked by git"


def test_every_folder_under_docs_figures_is_named_by_a_page():
    """No run data that no page cites: each folder under docs/figures is named (or matched by a
    command's glob) in the README or a docs/ page."""
    import fnmatch
    import re

    root = Path(__file__).resolve().parents[1]
    text = "\n".join(p.read_text() for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))])
    named = {p.rstrip("/") for p in re.findall(r"(?:docs/)?figures/[\w./=*{},-]+", text)}
    named = {("docs/" + p if not p.startswith("docs/") else p).split("/")[2] for p in named if p.count("/") >= 2}
    folders = sorted(d.name for d in (root / "docs" / "figures").iterdir() if d.is_dir())
    assert folders
    uncited = [f for f in folders if not any(fnmatch.fnmatch(f, n) or n.startswith("{") and f in n for n in named)]
    assert not uncited, f"folders under docs/figures no page names: {uncited}"


def _frontier_table():
    from ucgr.report import tables

    return tables


def test_generated_tables_in_the_docs_match_their_data():
    """Every table between `<!-- table: ucgr table DIRS -->` and
    `<!-- end table -->` is what that command makes from the committed run folders today."""
    import re

    mod = _frontier_table()
    found = 0
    for page in [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md")):
        for _, dirs, body, _ in re.findall(mod.MARKED, page.read_text(), flags=re.S):
            found += 1
            assert body.strip() == mod._make(dirs.split(), ROOT).strip(), \
                f"{page.name}: the table of {dirs} is stale; regenerate it with the command in its marker"
    assert found >= 1


def test_a_marker_reads_as_the_command_does_and_a_missing_folder_is_an_error():
    """A marker in the mode form (``summary --by X DIR``) gives the table its flag form gives, as
    ``ucgr table`` does; a folder that is not there raises rather than printing another table."""
    import pytest

    mod = _frontier_table()
    run = "docs/figures/navix-keycorridor-s3r2-random-1200k"
    summary = mod._make(["summary", "--by", "steps", run], ROOT)
    assert summary == mod._make(["--summary", "--by", "steps", run], ROOT)
    assert summary.splitlines()[0].split("|")[-2].strip() == "ucgr > crl"
    assert mod._make(["runs", run], ROOT) == mod._make([run], ROOT) != summary
    with pytest.raises(FileNotFoundError, match="no such path"):
        mod._make(["summary", run + "-typo"], ROOT)


def test_the_readme_summary_shows_only_runs_at_todays_defaults(tmp_path):
    """The README's table (``--summary``) takes a run folder only if it trained at today's defaults
    for its task and method; another method's own settings do not count."""
    import json
    import shutil

    mod = _frontier_table()
    src = ROOT / "docs" / "figures" / "pointmaze-hardest-substate"
    for name in ("ucgr", "mega"):
        shutil.copytree(src / f"pointmaze-hardest__substate__{name}", tmp_path / name)
    from ucgr.report import verdicts

    row = verdicts.summary_table([tmp_path]).splitlines()[2].split("|")
    assert row[1].strip().startswith("pointmaze-hardest, substate, easy")
    # ucgr and mega shown (IQM, interval, seeds); achieved and crl not run
    assert "(3)" in row[2] and "(3)" in row[3] and row[4].strip() == row[5].strip() == "not run"
    cfg_file = tmp_path / "ucgr" / "config.json"
    cfg = json.loads(cfg_file.read_text())
    cfg_file.write_text(json.dumps({**cfg, "mega_candidates": 7}))
    assert verdicts.off_defaults(tmp_path / "ucgr") == {}
    cfg_file.write_text(json.dumps({**cfg, "ucgr_subset": 256}))
    assert verdicts.off_defaults(tmp_path / "ucgr") == {"ucgr_subset": (256, 16)}
    row = verdicts.summary_table([tmp_path]).splitlines()[2].split("|")
    assert row[2].strip() == "not run" and "(3)" in row[3]


def test_the_summary_by_a_setting_gives_a_row_per_value_and_refuses_other_changes(tmp_path):
    """``--summary --by SETTING``: runs off the defaults in that one setting get their own row (with
    the ucgr > crl column); a run off the defaults in any other setting is left out, unless ``--by``
    names it too (``gamma,batch_size``); a name that is not a setting is one line and exit 2."""
    import json
    import shutil

    from click.testing import CliRunner

    from ucgr.cli import cli
    from ucgr.report import verdicts

    src = ROOT / "docs" / "figures" / "pointmaze-hardest-substate"
    for name in ("ucgr", "mega"):
        shutil.copytree(src / f"pointmaze-hardest__substate__{name}", tmp_path / name)
    cfg_file = tmp_path / "mega" / "config.json"
    cfg = json.loads(cfg_file.read_text())
    cfg_file.write_text(json.dumps({**cfg, "gamma": 0.5}))
    lines = verdicts.summary_table([tmp_path], by="gamma").splitlines()
    assert lines[0].split("|")[2].strip() == "gamma" and lines[0].split("|")[-2].strip() == "ucgr > crl"
    values = {ln.split("|")[2].strip(): ln for ln in lines[2:]}
    assert set(values) == {"0.5", "0.99"} and len(lines) == 2 + 2 * 2   # two goal sets (easy, hard) per value
    assert "(3)" in values["0.5"].split("|")[4] and values["0.5"].split("|")[3].strip() == "not run"
    cfg_file.write_text(json.dumps({**cfg, "gamma": 0.5, "batch_size": 64}))
    assert "0.5" not in {ln.split("|")[2].strip() for ln in verdicts.summary_table([tmp_path], by="gamma").splitlines()[2:]}
    marker = _frontier_table()._make(["--summary", "--by", "gamma", str(tmp_path)])   # as a page's marker reads
    assert marker.splitlines()[0] == lines[0]
    # several settings: a run off the defaults in those alone is a row of its values (an earlier default)
    two = verdicts.summary_table([tmp_path], by=("gamma", "batch_size")).splitlines()
    assert [c.strip() for c in two[0].split("|")[2:4]] == ["gamma", "batch_size"]
    assert {tuple(c.strip() for c in ln.split("|")[2:4]) for ln in two[2:]} == {("0.5", "64"), ("0.99", "256")}
    assert _frontier_table()._make(["--summary", "--by", "gamma,batch_size", str(tmp_path)]) == "\n".join(two)
    out = CliRunner().invoke(cli, ["table", "summary", "--by", "gamma,batch_size", str(tmp_path)])
    assert out.exit_code == 0 and out.output.strip() == "\n".join(two)
    out = CliRunner().invoke(cli, ["table", "summary", "--by", "nope", str(tmp_path)])
    assert out.exit_code == 2 and "'nope' is not a setting" in out.output


def test_the_claims_table_keeps_budgets_apart_and_joins_near_equal_ones(tmp_path):
    """``--final`` rows: one task at 1M and at 5M is two rows; runs of one 5M budget that stopped at
    4.94M and 4.98M (10 or 20 evaluations) are one row, its span shown."""
    import csv

    mod = _frontier_table()
    head = ["task", "goal", "eval_set", "method", "settings", "seeds", "env_steps", "run", "success_mean"]
    rows = [("ucgr", 991232, 0.1), ("ucgr", 4984832, 0.2), ("mega", 4943872, 0.3)]
    f = tmp_path / "final.csv"
    with open(f, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(head)
        for m, steps, v in rows:
            w.writerow(["antmaze-u", "substate", "easy", m, "", 1, steps, f"antmaze-u-{m}", v])
    lines = mod.final_csv_table([f]).splitlines()[2:]
    assert [ln.split("|")[3].strip() for ln in lines] == ["991,232", "4,943,872–4,984,832"]
    assert [c.strip() for c in lines[1].split("|")[5:7]] == ["0.20", "0.30"]


def test_the_layouts_the_docs_train_on_are_valid():
    """Every maze under docs/mazes/ (run with --maze in docs/results.md) is a valid layout with the
    evaluation sets the docs state for it."""
    from ucgr.envs.layouts import Layout

    mazes = sorted((ROOT / "docs" / "mazes").glob("*.txt"))
    assert mazes
    for m in mazes:
        layout = Layout.from_text(m.read_text(), m.stem)
        assert layout.easy and layout.hard, m.name
    snake = Layout.from_text((ROOT / "docs" / "mazes" / "snake.txt").read_text(), "snake")
    assert (len(snake.easy), len(snake.hard), snake.longest_goal_path()) == (24, 11, 25)


def test_every_test_in_the_reliability_table_exists():
    """docs/reliability.md's table of promises names tests (``file.py::name``, then bare names of the
    same file): each is a test function of that file."""
    import re

    doc = (ROOT / "docs" / "reliability.md").read_text()
    table = doc[doc.index("## Each promise beside the test that checks it"):]
    named = 0
    for line in table.splitlines():
        if not line.startswith("| ") or line.count("|") < 3:
            continue
        cell, current = line.rsplit("|", 2)[-2], None
        for ref in re.findall(r"`([\w.]+\.py::)?(test_\w+)", cell):
            current = ref[0][:-2] if ref[0] else current
            if current is None:
                continue
            assert f"def {ref[1]}(" in (ROOT / "tests" / current).read_text(), (current, ref[1])
            named += 1
    assert named >= 40, named
