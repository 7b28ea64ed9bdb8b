"""`sgdt reproduce`: the smoke profile end to end (every study's plumbing), its resume, its
errors, the reuse of shipped checkpoints, and the paper's numbers against the paper's text."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest

from conftest import run_sgdt
from sgdt.eval import paper
from sgdt.eval.reproduce import STUDIES
from sgdt.eval.reproduce.runner import _matches, _weights_sha
from sgdt.gcdt.train import TrainConfig

ROOT = Path(__file__).resolve().parents[2]
# the paper's LaTeX, laid beside the clone (or where SGDT_PAPER_TEX says)
PAPER_TEX = Path(os.environ.get("SGDT_PAPER_TEX", ROOT.parent / "shared" / "seed"
                                / "000_046f07bd685fa183.txt"))


SMOKE = ["reproduce", "--profile", "smoke", "--workers", "1"]


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """One ``sgdt reproduce --profile smoke`` for the tests that read it: (its --out folder,
    the finished process). The tests that use it share an xdist group, so it runs once."""
    out = tmp_path_factory.mktemp("smoke") / "rep"
    first = run_sgdt(*SMOKE, "--out", str(out), timeout=900)
    assert first.returncode == 0, first.stderr[-2000:]
    return out, first


@pytest.mark.slow
@pytest.mark.llm
@pytest.mark.xdist_group("smoke")
def test_smoke_profile_writes_every_study_and_a_rerun_resumes(smoke_run):
    out, first = smoke_run
    args = [*SMOKE, "--out", str(out)]
    report = json.loads((out / "report.json").read_text())
    for study in STUDIES:
        assert set(report[study]) == ({"paper", "ours", "unseen_3", "observation", "default_obs",
                                       "validation", "validation_unseen_3",
                                       "observation_if_chosen_on_test", "sort"}
                                      if study == "table2" else {"paper", "ours"}), study
    # what the smoke profile ran, cell by cell (its numbers mean nothing; its shape does)
    assert {r["task"] for r in report["table1"]["ours"]} == {"sandwich-5"}
    assert set(report["table2"]["ours"]) == {"5", "6", "8"}
    assert report["table2"]["default_obs"] == "paper"
    for row in report["table2"]["ours"].values():
        assert set(row) == {"with", "without", "subgoal_obs_with", "subgoal_obs_without"}
        assert row["with"]["use_goals"] and not row["without"]["use_goals"]
        assert row["subgoal_obs_with"]["use_goals"] and not row["subgoal_obs_without"]["use_goals"]
        assert row["with"]["episodes"] == 2 and 0 <= row["with"]["success_rate"] <= 100
    for row in report["table2"]["unseen_3"].values():  # both observations on unseen foods
        assert row["with"]["unseen"] and row["subgoal_obs_with"]["change"] == 3
    assert report["table2"]["observation"]["pick"] in ("paper", "subgoal")
    # cube sorting's row: its own three-arm GCDT on the test split's layouts of either rule
    for rule in ("any", "roco"):
        cell = report["table2"]["sort"][rule]
        assert cell["task"] == "sort" and cell["layout"] == rule and cell["split"] == "test"
        assert cell["episodes"] == 2 and cell["seeds"][0] == 10000
    assert "Cube sorting (three arms" in (out / "report.md").read_text()
    # the observation is chosen on validation episodes, the test split only reports
    for n, row in report["table2"]["validation"].items():
        assert set(row) == {"with", "subgoal_obs_with"}
        assert row["with"]["split"] == "validation" and row["with"]["seeds"][0] == 20000
        assert report["table2"]["ours"][n]["with"]["split"] == "test"
    for name, obs in (("default", "paper"), ("paper-obs-without-subgoals", "paper"),
                      ("subgoal-obs-with-subgoals", "subgoal"),
                      ("subgoal-obs-without-subgoals", "subgoal")):
        [model] = (out / "work").glob(f"model-{name}-*.json")
        config = json.loads((Path(json.loads(model.read_text())["path"]) / "config.json")
                            .read_text())
        assert config["obs"] == obs, name
    assert report["zero_shot"]["ours"]["items"] == 8
    cells = report["changed_items"]["ours"]
    assert "impossible" in cells["known"]["6"]["3"]  # two known foods lie outside that recipe
    assert all("success_rate" in cells["unseen"][n][k] for n in ("5", "6") for k in "123")
    for direction in ("sandwich_to_grocery", "grocery_to_sandwich"):
        assert sorted(report["cross_task"]["ours"][direction], key=int) == ["0", "1", "2"]
    # a few-shot fine-tune replays as many episodes of the pre-training task as it has new ones
    for direction, new, old in (("sandwich_to_grocery", "grocery-6", "sandwich-5"),
                                ("grocery_to_sandwich", "sandwich-5", "grocery-6")):
        for n in ("1", "2"):
            [model] = (out / "work").glob(f"model-{direction}-n{n}-seed0-*.json")
            record = json.loads((Path(json.loads(model.read_text())["path"]) / "training.json")
                                .read_text())
            # a small point makes as many passes over its episodes as a large one, not more
            assert record["step"] == {"1": 6, "2": 10}[n], record["step"]
            names = [Path(d).name for d in record["data"]]
            assert len(names) == 2 and names[0].startswith(f"data-{new}-n{n}-s") \
                and names[1].startswith(f"data-{old}-n{n}-s"), names
            assert report["cross_task"]["ours"][direction][n]["replayed"] <= int(n)
    md = (out / "report.md").read_text()
    for heading in ("Table 1", "Table 2", "Zero-shot", "Changed items", "Few-shot"):
        assert f"## {heading}" in md
    assert "![cross-task](cross-task.png)" in md and "52.5 %" in md
    png = (out / "cross-task.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000

    # a rerun finds every job done: nothing is recomputed and the numbers are the same
    work = sorted((out / "work").glob("*.json"))
    stamps = {p: p.stat().st_mtime_ns for p in work}
    # a superseded result beside them (another success check's record and its episodes)
    stale = [out / "work" / "eval-default-0123456789-sandwich-5-n2-h1-contact.json",
             out / "work" / "data-sandwich-5-n2-s0-paper"]
    stale[0].write_text("{}")
    stale[1].mkdir()
    folders = sorted(p for p in (out / "work").iterdir() if p.is_dir() and p not in stale)
    again = run_sgdt(*args, "--prune", timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    # --prune moves them out, and nothing that this run names
    assert not any(p.exists() for p in stale) and "moved 2 superseded results" in again.stdout
    assert sorted(p.name for p in (out / "superseded").glob("*/*")) == sorted(p.name
                                                                               for p in stale)
    assert sorted(p for p in (out / "work").iterdir() if p.is_dir()) == folders
    # a smoke run cannot prune a folder another profile's report names
    report_json = json.loads((out / "report.json").read_text())
    (out / "report.json").write_text(json.dumps({**report_json, "profile": {"name": "paper"}}))
    refused = run_sgdt(*args, "--prune", timeout=300)
    assert refused.returncode == 2 and "written by the paper profile" in refused.stderr
    (out / "report.json").write_text(json.dumps(report_json))
    # in a log (no terminal) progress is a line per job: what ran, what was found done
    ran = re.findall(r"^(\S+): took \d+ s; ~\d+ min left$", first.stderr, re.M)
    assert sorted(set(ran)) == sorted(p.stem for p in work), first.stderr[-2000:]
    assert re.findall(r"^(\S+): done before;", again.stderr, re.M) and "took" not in again.stderr
    assert {p: p.stat().st_mtime_ns for p in work} == stamps
    rerun = json.loads((out / "report.json").read_text())
    assert {k: rerun[k] for k in STUDIES} == {k: report[k] for k in STUDIES}

    # an evaluation lost (as if killed before its result was written) is the only job redone,
    # and it comes back the same: episodes are seeded
    [lost] = (out / "work").glob("eval-model-default-*-sandwich-5-n2-h1-strict.json")
    before = json.loads(lost.read_text())
    lost.unlink()
    third = run_sgdt(*args, "--only", "table2", timeout=300)
    assert third.returncode == 0, third.stderr[-2000:]
    timing = ("inference_ms_per_step",)  # measured, not computed: differs run to run
    again_row = json.loads(lost.read_text())
    assert {k: v for k, v in again_row.items() if k not in timing} == \
        {k: v for k, v in before.items() if k not in timing}
    assert {p: p.stat().st_mtime_ns for p in work if p != lost} == \
        {p: s for p, s in stamps.items() if p != lost}


def _cells(rates, steps):
    """Cells as Table 2 writes them with the paper's state as the default: (subgoal, paper)."""
    return {str(n): {"subgoal_obs_with": {"success_rate": a, "mean_steps": sa},
                     "with": {"success_rate": b, "mean_steps": sb}}
            for n, (a, b), (sa, sb) in zip((5, 6, 8), rates, steps)}


@pytest.mark.parametrize("default", ["paper", "subgoal"])
def test_the_papers_state_is_picked_only_if_it_does_at_least_as_well(default):
    from sgdt.eval.reproduce import choose_observation

    def cells(rates, steps):  # the same numbers, in the columns of either default
        table = _cells(rates, steps)
        if default == "subgoal":
            table = {n: {"with": row["subgoal_obs_with"], "paper_obs_with": row["with"]}
                     for n, row in table.items()}
        return table

    paper = "with" if default == "paper" else "paper_obs_with"
    tie = cells([(100, 100)] * 3, [(50, 49), (60, 61), (80, 80)])
    unseen = cells([(100, 100)], [(52, 52)])
    choice = choose_observation(tie, unseen, default)
    assert choice["pick"] == "paper" and choice["agrees"] == (default == "paper")
    slower = cells([(100, 100)] * 3, [(50, 51), (60, 61), (80, 80)])
    choice = choose_observation(slower, unseen, default)
    assert choice["pick"] == "subgoal" and not choice["paper_state_short"]
    assert choice["mean_steps"] == {"subgoal": 60.5, "paper": 61.0}
    unseen["5"][paper]["success_rate"] = 99
    choice = choose_observation(tie, unseen, default)
    assert choice["pick"] == "subgoal"
    assert choice["paper_state_short"] == ["5 items, 3 unseen foods: 99 % against 100 %"]


@pytest.mark.parametrize("args,message", [
    (["--profile", "huge"], "unknown profile 'huge'"),
    (["--only", "table2,table9"], "unknown study table9"),
    (["--only", "table2", "--prune"], "--prune moves out every result this run does not name"),
])
def test_reproduce_refuses_unknown_profiles_and_studies(tmp_path, args, message):
    result = run_sgdt("reproduce", "--out", str(tmp_path / "r"), *args)
    assert result.returncode == 2 and message in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "r" / "report.json").exists()


def test_prune_moves_out_the_results_and_folders_this_run_does_not_name(tmp_path,
                                                                         monkeypatch):
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    runner = Runner(tmp_path / "run", PROFILES["smoke"])
    work = runner.work

    def collect():
        (work / "data-new").mkdir()
        (work / "data-new" / "episodes.h5").write_text("x")
        return {"path": str(work / "data-new"), "sha256": "a"}

    runner.do(Job("data-new", "collect", 1, collect))
    runner.do(Job("eval-new", "evaluate", 1, lambda: {"success_rate": 100.0}))
    # superseded: a record with its folder, a folder no record names (a killed training), a
    # link to a folder elsewhere
    (work / "data-old.json").write_text(json.dumps({"path": str(work / "data-old")}))
    (work / "data-old").mkdir()
    (work / "data-old" / "episodes.h5").write_text("old")
    (work / "model-half").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (work / "linked").symlink_to(tmp_path / "elsewhere")
    # a record of this run's that was written in another clone: its folder is still its own
    (work / "model-m.json").write_text(json.dumps({"path": "/elsewhere/work/model-m-ab"}))
    (work / "model-m-ab").mkdir()
    assert runner.record("model-m") is not None
    # a fine-tune named only through trained_and_scored (a worker may train it): kept
    train = Job("model-f", "train", 1, lambda: pytest.fail("its score stands: not trained"))
    score = Job("eval-model-f", "evaluate", 1, lambda: {"success_rate": 50.0})
    (work / "model-f.json").write_text(json.dumps({"path": str(work / "model-f")}))
    (work / "eval-model-f.json").write_text(json.dumps({"success_rate": 50.0}))
    monkeypatch.setattr(runner, "trained_and_scored_jobs", lambda spec: (train, score))
    assert runner.trained_and_scored([{}]) == [{"success_rate": 50.0}]
    moved = runner.prune()
    assert sorted(p.name for p in moved) == ["data-old", "data-old.json", "linked",
                                            "model-half"]
    assert {p.parent for p in moved} == {next((tmp_path / "run" / "superseded").iterdir())}
    assert (moved[0] / "episodes.h5").read_text() == "old"  # moved, not lost
    assert (tmp_path / "elsewhere").is_dir()  # a link is moved, not what it points to
    assert sorted(p.name for p in work.iterdir()) == ["data-new", "data-new.json",
                                                      "eval-model-f.json", "eval-new.json",
                                                      "model-f.json", "model-m-ab",
                                                      "model-m.json"]


def test_a_shipped_checkpoint_stands_in_only_for_its_own_data_and_config(tmp_path):
    cfg = TrainConfig(steps=6000, seed=0)
    record = {"train": {**vars(cfg), "checkpoint_every": 250, "threads": 2},
              "data_sha256": ["aa", "bb"], "init": None, "step": 6000}
    (tmp_path / "training.json").write_text(json.dumps(record))
    data = [{"sha256": "aa"}, {"sha256": "bb"}]
    assert _matches(tmp_path, data, cfg, None)
    assert not _matches(tmp_path, [{"sha256": "aa"}, {"sha256": "cc"}], cfg, None)
    assert not _matches(tmp_path, data[:1], cfg, None)
    assert not _matches(tmp_path, data, TrainConfig(steps=6000, seed=1), None)
    assert not _matches(tmp_path, data, TrainConfig(steps=6000, lr=1e-3), None)
    assert not _matches(tmp_path, data, cfg, "checkpoints/default")  # a fine-tune is not it
    record["step"] = 3000  # an unfinished run
    (tmp_path / "training.json").write_text(json.dumps(record))
    assert not _matches(tmp_path, data, cfg, None)
    assert not _matches(tmp_path / "missing", data, cfg, None)


def test_a_reused_shipped_checkpoint_is_found_where_this_install_keeps_it(tmp_path):
    from sgdt.data import data_dir
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    runner = Runner(tmp_path, PROFILES["paper"])
    # recorded by a run in another clone that has since been removed
    runner.path("model-default-x").write_text(json.dumps(
        {"path": "/gone/clone/checkpoints/default", "reused": True, "shipped": "default"}))
    own = tmp_path / "own"
    own.mkdir()
    runner.path("model-own-y").write_text(json.dumps({"path": str(own), "reused": False}))
    never = Job("model-default-x", "train", 1, lambda: pytest.fail("a finished job ran again"))
    assert runner.do(never)["path"] == str(data_dir("checkpoints") / "default")
    assert runner.do(Job("model-own-y", "train", 1, never.run))["path"] == str(own)
    # reused now: the file names the checkpoint only, the result locates it all the same
    fresh = Job("model-default-z", "train", 1, lambda: {"reused": True, "shipped": "default"})
    assert runner.do(fresh)["path"] == str(data_dir("checkpoints") / "default")
    assert "path" not in json.loads(runner.path("model-default-z").read_text())


@pytest.mark.skipif(not PAPER_TEX.is_file(), reason="the paper's LaTeX is not beside the repo")
def test_the_paper_numbers_are_the_papers():
    tex = PAPER_TEX.read_text()
    curves = re.findall(r"\\addplot\[color=(\w+).*?coordinates \{(.*?)\};", tex, re.S)
    points = {color: {x: float(y) for x, y in re.findall(r"\((\d+),([\d.]+)\)", body)}
              for color, body in curves}
    ours = paper.CROSS_TASK
    assert {k: float(v) for k, v in ours["sandwich_to_grocery"].items()} == points["blue"]
    assert {k: float(v) for k, v in ours["grocery_to_sandwich"].items()} == points["red"]
    changed = re.search(r"Changed Items &.*?\\end\{tabular\}", tex, re.S).group(0)
    rows = re.findall(r"(\d) item\}\s*&\s*([\d.]+)\\%\s*&\s*([\d.]+)\\%", changed)
    assert {k: (float(a), float(b)) for k, a, b in rows} == {
        k: (paper.CHANGED_ITEMS["5"][k], paper.CHANGED_ITEMS["6"][k]) for k in "123"}
    assert f"{paper.ZERO_SHOT['success']:.2f}\\%" in tex
    with_row = re.search(r"With Subgoals\s*&\s*([\d.]+)\\% & ([\d.]+)\\% & ([\d.]+)\\%", tex)
    without_row = re.search(r"Without Subgoals\s*&\s*([\d.]+)\\% & ([\d.]+)\\% & ([\d.]+)\\%", tex)
    for n, w, wo in zip("568", with_row.groups(), without_row.groups()):
        assert (paper.TABLE2[n]["with"], paper.TABLE2[n]["without"]) == (float(w), float(wo))
    lengths = re.search(r"trajectory lengths are \$(\d+)\$, \$(\d+)\$, and \$(\d+)\$", tex)
    assert [paper.TABLE2[n]["length"] for n in "568"] == [int(x) for x in lengths.groups()]
    planner = re.findall(r"\\makecell\{([\d.]+)\\%\\\\([\d.]+)\}", tex)
    assert [(row["accuracy"], row["replans"]) for row in paper.TABLE1.values()] == \
        [(float(a), float(r)) for a, r in planner]


def test_the_retrain_scripts_collect_with_the_one_perturbation_recipe(tmp_path):
    """The shipped checkpoints' recipes take the expert's perturbations from the constant
    reproduce's data jobs use (their data hashes must agree), and live outside checkpoints/,
    which ships in the wheel. Run with an echoing CLI: what each script would run."""
    import subprocess
    import sys

    from sgdt.eval.reproduce import PERTURB, perturb_flags

    assert not list((ROOT / "checkpoints").glob("*.sh"))
    # the shipped checkpoints' data hashes were recorded with these perturbations
    assert PERTURB == {"noise": 0.005, "detour": 0.15, "hesitate": 0.08, "miss": 0.3}
    env = {**os.environ, "SGDT": "echo sgdt", "PYTHON": sys.executable,
           "SGDT_RETRAIN_DATA": str(tmp_path / "data")}
    def echoed(name: str) -> tuple[Path, list[str], list[str]]:
        """(OUT, every line the script echoed, its `sgdt collect` lines)."""
        out = tmp_path / name
        run = subprocess.run(["bash", str(ROOT / "scripts" / "retrain" / f"{name}.sh"), str(out)],
                             env=env, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        lines = run.stdout.splitlines()
        return out, lines, [line for line in lines if line.startswith("sgdt collect ")]

    for name, datasets in (("retrain", 3), ("retrain-grocery", 1),
                           ("retrain-grocery-pretrained", 1), ("retrain-zero-shot", 2)):
        out, lines, collect = echoed(name)
        assert len(collect) == datasets, lines
        assert all(f" {perturb_flags()} --obs paper --out " in line for line in collect), lines
        assert lines[-1].startswith("sgdt train ") and f" --out {out} " in lines[-1], lines
    # the recipes that collect once and resume their training (_common.sh's collect_once and
    # train_resumable): every dataset collected is trained on, into OUT, with the seed
    for name, datasets, sim, args in (
            ("retrain-sort", 1, None, ["--steps", "8000"]),
            ("retrain-sort-rocobench", 1, "rocobench",
             ["--steps", "3000", "--lr", "3e-4", "--init", "checkpoints/sort"]),
            ("retrain-sandwich-rocobench", 3, "rocobench",
             ["--steps", "3000", "--lr", "3e-4", "--init", "checkpoints/default"])):
        out, lines, collect = echoed(name)
        assert len(collect) == datasets and all(
            f" {perturb_flags()} --obs paper" in line
            and (f" --sim {sim} " in line if sim else " --sim " not in line)
            for line in collect), lines
        folders = [line.rsplit(" --out ", 1)[1] for line in collect]
        assert lines[-1].split() == ["sgdt", "train", *folders, "--out", str(out), "--seed", "0",
                                     *args], lines
    for readme in (ROOT / "checkpoints").glob("*/README.md"):  # their recipes, as documented
        text = readme.read_text()
        assert "checkpoints/retrain" not in text, readme
        assert "$PERTURB" not in text or f"`{perturb_flags()}`" in text, readme


def test_readme_section_is_rewritten_from_the_report_and_nothing_else(tmp_path):
    from sgdt.errors import InputError
    from sgdt.eval.reproduce import PROFILES, README_BEGIN, README_END, update_readme

    cell = {"success_rate": 93.0, "success_ci95": [86.3, 96.6], "subgoal_rate": 99.5}
    report = {"profile": {**vars(PROFILES["paper"])},
              "zero_shot": {"paper": paper.ZERO_SHOT, "ours": {**cell, "items": 8}}}
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nbefore\n\n{README_BEGIN}\nstale 12.3 %\n{README_END}\n\nafter\n")
    update_readme(readme, report, "benchmarks/results/reproduce/cross-task.png")
    text = readme.read_text()
    assert text.startswith("# Title\n\nbefore\n\n" + README_BEGIN)
    assert text.endswith(README_END + "\n\nafter\n") and "stale" not in text
    assert "### Zero-shot" in text and "93.0 % [86.3, 96.6]" in text and "72.35 %" in text
    readme.write_text("no markers\n")
    with pytest.raises(InputError, match="no generated section"):
        update_readme(readme, report, "x.png")
    assert readme.read_text() == "no markers\n"


def test_a_reused_shipped_checkpoint_does_not_count_as_free_training(tmp_path):
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    seen = []
    runner = Runner(tmp_path, PROFILES["smoke"], progress=lambda job, s: seen.append(s))
    runner.do(Job("model-a", "train", 6000, lambda: {"reused": True, "shipped": "default"}))
    runner.do(Job("eval-b", "evaluate", 10, lambda: {"success_rate": 1.0}))
    assert seen[0] is None and seen[1] is not None  # the reuse reports as done before
    assert runner.spent["estimated"] == Job("eval-b", "evaluate", 10, None).estimate


def test_a_result_whose_files_are_gone_is_redone_and_a_shipped_one_is_not(tmp_path):
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    runner = Runner(tmp_path / "run", PROFILES["smoke"])
    folder = tmp_path / "data-x"
    folder.mkdir()
    calls = []

    def collect():
        calls.append(1)
        folder.mkdir(exist_ok=True)
        return {"path": str(folder), "sha256": "abc"}

    job = Job("data-x", "collect", 1, collect)
    runner.do(job)
    runner.do(job)
    assert len(calls) == 1  # read back while its folder exists
    folder.rmdir()  # a fresh clone of committed results: the result is there, the data not
    assert runner.do(job)["path"] == str(folder) and len(calls) == 2 and folder.is_dir()
    # a shipped checkpoint's record may name where another clone kept it: located, not redone
    runner.path("model-s").write_text(json.dumps(
        {"path": "/gone/clone/checkpoints/default", "reused": True, "shipped": "default"}))
    runner.do(Job("model-s", "train", 1, lambda: pytest.fail("a shipped result was redone")))


def test_data_are_collected_again_only_for_a_job_that_has_to_run(tmp_path):
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    seen, ran = [], []
    runner = Runner(tmp_path / "run", PROFILES["smoke"],
                    progress=lambda job, s: seen.append((job.key, s is None)))
    folder = tmp_path / "episodes"

    def collect():
        ran.append("collect")
        folder.mkdir(exist_ok=True)
        return {"path": str(folder), "sha256": "abc"}

    data = Job("data-a", "collect", 1, collect)

    def build(rows):  # a score named by the data's hash
        return [Job(f"eval-{rows[0]['sha256']}", "evaluate", 1,
                    lambda: {"success_rate": float(folder.is_dir())})]

    rows, [score] = runner.given([data], build)
    assert ran == ["collect"] and runner.do(score) == {"success_rate": 1.0}
    folder.rmdir()  # a clone: the records, not the episodes
    seen.clear()
    rows, [again] = runner.given([data], build)
    assert ran == ["collect"] and not folder.exists()  # the score is done: nothing collected
    assert again.key == score.key and rows[0]["sha256"] == "abc"
    assert seen == [("data-a", True)]  # reported once, as done before
    runner.path(score.key).unlink()  # the score to do again: its data are collected again
    runner.given([data], build)
    assert ran == ["collect", "collect"] and folder.is_dir()


def test_a_models_scores_are_named_by_its_training_job_and_outlive_its_weights(tmp_path,
                                                                              monkeypatch):
    from sgdt.data import data_dir
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    seen = []
    runner = Runner(tmp_path / "run", PROFILES["smoke"],
                    progress=lambda job, s: seen.append((job.key, s is None)))
    monkeypatch.setattr(runner, "_held_out", lambda ck, task, items, change=0, unseen=False,
                        split="test", layout=None: {"checkpoint": ck, "items": items,
                                                    "split": split,
                                                    "weights_sha256": _weights_sha(ck)})
    ran, episodes, weights = [], tmp_path / "episodes", tmp_path / "weights"

    def collect():
        ran.append("collect")
        episodes.mkdir(exist_ok=True)
        return {"path": str(episodes), "sha256": "abc"}

    def train(data):
        assert Path(data[0]["path"]).is_dir()  # its episodes are there when it trains
        ran.append("train")
        weights.mkdir(exist_ok=True)
        (weights / "model.safetensors").write_bytes(b"w")
        return {"path": str(weights), "reused": False}

    data = Job("data-a", "collect", 1, collect)

    def build(rows):
        return Job(f"model-m-{rows[0]['sha256']}", "train", 1, lambda: train(rows))

    cells = [dict(task="sandwich", items=5, label="m"),
             dict(task="sandwich", items=6, label="m", split="validation")]
    model, scores = runner.scored([data], build, cells)
    assert ran == ["collect", "train"] and model["path"] == str(weights)
    assert [s["items"] for s in scores] == [5, 6] and scores[1]["split"] == "validation"
    assert runner.path("eval-model-m-abc-sandwich-5-n2-h1-strict").is_file()
    assert runner.path("eval-model-m-abc-sandwich-6-n2-h1-strict-validation").is_file()
    shutil.rmtree(episodes), shutil.rmtree(weights)  # a clone: the records, not the files
    seen.clear()
    assert runner.scored([data], build, cells)[1] == scores and ran == ["collect", "train"]
    assert [k for k, done in seen if done] == ["data-a", "model-m-abc", *(
        f"eval-model-m-abc-sandwich-{n}" for n in ("5-n2-h1-strict", "6-n2-h1-strict-validation"))]
    # without the model's record its scores still stand
    runner.path("model-m-abc").unlink()
    model, again = runner.scored([data], build, cells)
    assert model is None and again == scores and ran == ["collect", "train"]
    # a score to do again: the model is trained again, from episodes collected again
    runner.path("eval-model-m-abc-sandwich-6-n2-h1-strict-validation").unlink()
    assert runner.scored([data], build, cells)[1] == scores
    assert ran == ["collect", "train"] * 2
    # with its weights at hand, a missing score needs neither episodes nor training
    runner.path("eval-model-m-abc-sandwich-5-n2-h1-strict").unlink()
    shutil.rmtree(episodes)
    assert runner.scored([data], build, cells)[1] == scores and ran == ["collect", "train"] * 2
    # other weights where the model's are (retrained elsewhere, copied in): scored again
    (weights / "model.safetensors").write_bytes(b"other")
    _, rescored = runner.scored([data], build, cells)
    assert [s["weights_sha256"] for s in rescored] == [_weights_sha(str(weights))] * 2
    assert rescored != scores and ran == ["collect", "train"] * 2

    # a shipped checkpoint standing in is scored where this install keeps it, its scores
    # named by the training job it stands in for
    default = data_dir("checkpoints") / "default"
    stood_in = []

    def stand_in():
        stood_in.append(1)
        return {"reused": True, "shipped": "default", "weights_sha256": _weights_sha(default)}

    shipped = Job("model-s", "train", 1, stand_in)
    _, [score] = runner.scored([data], lambda rows: shipped, cells[:1])
    assert score["checkpoint"] == str(default) and stood_in == [1]
    assert runner.path("eval-model-s-sandwich-5-n2-h1-strict").is_file()
    assert runner.scored([data], lambda rows: shipped, cells[:1])[1] == [score]
    # the shipped weights replaced: whether they stand in is decided again, and they are
    # scored again
    record = json.loads(runner.path("model-s").read_text())
    runner.path("model-s").write_text(json.dumps({**record, "weights_sha256": "f" * 64}))
    runner.path("eval-model-s-sandwich-5-n2-h1-strict").write_text(
        json.dumps({**score, "weights_sha256": "f" * 64, "items": 0}))
    assert runner.scored([data], lambda rows: shipped, cells[:1])[1] == [score]
    assert stood_in == [1, 1]


def test_a_job_run_again_loses_its_old_record_first(tmp_path):
    from sgdt.eval.reproduce import PROFILES, Job, Runner

    runner = Runner(tmp_path / "run", PROFILES["smoke"])
    runner.path("model-x").write_text(json.dumps({"path": str(tmp_path / "gone")}))

    def killed():
        (tmp_path / "gone").mkdir()  # a training cut short: its first weights saved
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runner.do(Job("model-x", "train", 1, killed))
    # the half-trained folder is not taken for the finished job's
    assert runner.record("model-x") is None and runner.needs(Job("model-x", "train", 1, None))


@pytest.mark.slow
def test_fine_tunes_in_worker_processes_score_as_in_one_and_scores_outlive_weights(tmp_path):
    import shutil

    from sgdt.data import data_dir
    from sgdt.eval.reproduce import PROFILES, Runner
    from sgdt.parallel import Backend

    profile = PROFILES["smoke"]
    timing = ("inference_ms_per_step", "checkpoint")  # measured, and where each run kept it
    results, seen = {}, {}
    for workers in (1, 2):
        seen[workers] = []
        runner = Runner(tmp_path / f"w{workers}", profile, Backend(workers=workers),
                        progress=lambda job, s, w=workers: seen[w].append((job.key, s)))
        data = [runner.do(runner.data("grocery", 6, 1, 3000))]
        specs = [{"model": {"name": f"p-seed{s}", "data": data, "steps": 4, "lr": 3e-4,
                            "seed": s, "init": str(data_dir("checkpoints") / "default")},
                  "score": {"task": "grocery", "items": 6, "label": f"p-seed{s}"}}
                 for s in (0, 1)]
        scores = runner.trained_and_scored(specs)
        results[workers] = [{k: v for k, v in sc.items() if k not in timing} for sc in scores]
        weights = sorted((runner.work).glob("p-seed*/model.safetensors"))
        assert len(weights) == 2
        results[workers, "weights"] = [w.read_bytes() for w in weights]
    assert results[1] == results[2] and results[1, "weights"] == results[2, "weights"]
    # every fine-tune and score reported once, as run now, in spec order
    ran = [key for key, s in seen[2] if not key.startswith("data-")]
    assert ran == [key for key, s in seen[1] if not key.startswith("data-")]
    assert len(ran) == 4 and len(set(ran)) == 4 and all(
        s is not None and s >= 0 for key, s in seen[2] if key in ran)
    assert results[1, "weights"][0] != results[1, "weights"][1]  # two seeds, two fine-tunes
    # the weights gone (not committed), the scores stand: nothing trains again
    for folder in (tmp_path / "w2" / "work").glob("p-seed*/"):
        shutil.rmtree(folder)
    runner = Runner(tmp_path / "w2", profile, Backend(workers=2))
    again = runner.trained_and_scored(specs)
    assert [{k: v for k, v in sc.items() if k not in timing} for sc in again] == results[2]
    assert not list((tmp_path / "w2" / "work").glob("p-seed*/"))


@pytest.mark.slow
@pytest.mark.llm
@pytest.mark.xdist_group("smoke")
def test_a_clone_of_committed_scores_collects_and_trains_nothing(tmp_path, smoke_run):
    """Every GCDT study from its results alone (the smoke run's job records, as a clone has
    them: no episodes, no weights). Table 2, zero-shot and changed items run nothing: their
    models' evaluations are keyed by the training jobs, not by weights a clone lacks. The
    few-shot study brings back its base models (it fine-tunes from their weights; the smoke
    profile trains them, seeded, to the same weights) and runs no point's data, fine-tune or
    evaluation again."""
    from sgdt.eval.reproduce import PROFILES, Runner, changed_items, cross_task, table2, \
        zero_shot

    out, _ = smoke_run
    report = json.loads((out / "report.json").read_text())
    (tmp_path / "work").mkdir()
    for record in (out / "work").glob("*.json"):  # a clone elsewhere: the folders are gone
        text = record.read_text().replace(str(out), str(tmp_path))
        (tmp_path / "work" / record.name).write_text(text)
    ran = []
    runner = Runner(tmp_path, PROFILES["smoke"],
                    progress=lambda job, s: ran.append(job.key) if s else None)
    for name, study in (("table2", table2), ("zero_shot", zero_shot),
                        ("changed_items", changed_items)):
        again = study(runner)
        assert not ran, (name, ran)
        # the same results, naming the clone's folder where a result names its checkpoint
        assert json.dumps(again, sort_keys=True) == \
            json.dumps(report[name], sort_keys=True).replace(str(out), str(tmp_path)), name
    first = report["cross_task"]
    again = cross_task(runner)
    base = {"data-sandwich-5-n2-s0-paper-x100", "data-sandwich-6-n2-s1000-paper-x100",
            "data-sandwich-8-n2-s2000-paper-x100", "data-grocery-6-n6-s4000-paper-x100"}
    redone = [k for k in ran if k not in base and not k.startswith(("model-default-",
                                                                     "model-grocery-pretrained-"))]
    assert ran and not redone, ran
    assert json.loads(json.dumps(again)) == first


def test_few_shot_steps_grow_with_the_episodes_up_to_the_cap():
    from dataclasses import replace

    from sgdt.eval.reproduce import PROFILES, finetune_steps

    paper = PROFILES["paper"]
    steps = [finetune_steps(paper, n) for n in paper.samples]
    assert steps == sorted(steps) and steps[0] < steps[-1] <= paper.finetune_steps
    assert finetune_steps(paper, 1) * 20 == finetune_steps(paper, 20)  # passes per episode
    capped = replace(paper, steps_per_sample=100)
    assert finetune_steps(capped, 10) == 1000 and finetune_steps(capped, 100) == 3000
    flat = replace(paper, steps_per_sample=0)
    assert {finetune_steps(flat, n) for n in paper.samples} == {paper.finetune_steps}


def test_a_table1_variant_without_its_adapter_is_said_missing_and_the_rest_runs(tmp_path,
                                                                                  monkeypatch):
    """The paper profile's Table 1 has a variant whose adapter is trained, not shipped: until
    it is, its rows are reported missing with the command that trains it, and the other
    variants' rows stand (here none is asked, so no job runs at all)."""
    import dataclasses

    from sgdt.eval import table1 as t1
    from sgdt.eval.reproduce import PROFILES, Runner
    from sgdt.eval.reproduce.report import to_markdown
    from sgdt.eval.reproduce.studies import table1

    monkeypatch.setitem(t1.VARIANTS, "ghost", ("checkpoints/planner-lora-ghost", None))
    monkeypatch.setitem(t1.TRAIN_HINT, "ghost", "bash scripts/retrain/ghost.sh")
    profile = dataclasses.replace(PROFILES["smoke"], table1={"ghost": {"free": 1}})
    ran = []
    runner = Runner(tmp_path, profile, progress=lambda job, s: ran.append(job.key))
    part = table1(runner)
    assert part["ours"] == [] and ran == []
    [gap] = part["missing"]
    assert gap["variant"] == "ghost" and gap["decodings"] == ["free"]
    assert gap["reason"] == ("its adapter checkpoints/planner-lora-ghost is not trained yet; "
                             "train it with: bash scripts/retrain/ghost.sh")  # no local path
    report = {"profile": dataclasses.asdict(profile), "table1": part}
    assert "Not run: variant `ghost`" in to_markdown(report)
    assert "missing" not in table1(Runner(tmp_path / "b", dataclasses.replace(
        PROFILES["smoke"], table1={})))
    # the paper profile names the adapter trained without the digest
    assert "no-digest" in PROFILES["paper"].table1
    # a run that cannot run a variant does not prune: its records would look superseded
    from sgdt.errors import InputError
    from sgdt.eval.reproduce import run as run_module

    monkeypatch.setitem(run_module.PROFILES, "ghostly", profile)
    monkeypatch.setattr(run_module, "STUDIES", ("table1",))  # a whole run of Table 1 alone
    with pytest.raises(InputError, match="--prune is refused while a Table 1 variant"):
        run_module.reproduce(tmp_path / "c", "ghostly", prune=True)
    assert (tmp_path / "c" / "report.json").is_file()  # the report is written all the same


def test_table1_jobs_of_sorting_are_keyed_by_its_own_prompt_files(tmp_path, monkeypatch):
    """An edit of sorting's context or argument order plans its rows again; the two-arm rows
    keep their keys (their prompt files are in the variant's tag)."""
    import dataclasses
    import shutil

    from sgdt.data import data_dir
    from sgdt.eval import table1 as t1
    from sgdt.eval.reproduce import PROFILES, Runner
    from sgdt.eval.reproduce.studies import table1

    folder = tmp_path / "prompts"
    shutil.copytree(data_dir("prompts"), folder)
    monkeypatch.setitem(t1.VARIANTS, "mine", ("none", str(folder)))
    profile = dataclasses.replace(PROFILES["smoke"], table1={"mine": {"free": 1}},
                                  table1_sort=("mine",), planner_tasks=("grocery",))

    class Keys(Runner):
        def do(self, job):
            self.keys.append(job.key)
            return {"row": {}}

    def keys():
        runner = Keys(tmp_path / "w", profile)
        runner.keys = []
        table1(runner)
        return dict(zip(("grocery", *t1.SORT_TASKS), runner.keys))

    before = keys()
    (folder / "formats" / "cube-sorting.txt").write_text("pick ?r ?c ?p\nput ?r ?c ?p\n")
    after = keys()
    assert after["grocery"] == before["grocery"]
    assert all(after[t] != before[t] for t in t1.SORT_TASKS)


def test_table1_cells_carry_their_interval_first_attempt_and_seconds():
    """A Table 1 row of the report gives accuracy and first-attempt accuracy each with its
    Wilson 95 % interval over the cell's problems, and a plan's mean seconds."""
    import dataclasses

    from sgdt.eval.reproduce import PROFILES
    from sgdt.eval.reproduce.report import to_markdown

    row = {"variant": "none", "adapter": "none", "decoding": "state", "task": "sandwich-5",
           "problems": 20, "accuracy": 95.0, "first_attempt_accuracy": 50.0,
           "avg_replans": 0.75, "mean_seconds": 6.25}
    report = {"profile": dataclasses.asdict(PROFILES["paper"]), "held_out": True,
              "table1": {"ours": [row]}}
    [line] = [x for x in to_markdown(report).splitlines() if x.startswith("| none | state")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[4] == "95.0 % [76, 99] / 0.75"  # 19 of 20: Wilson [76.4, 99.1]
    assert cells[5] == "50.0 % [30, 70]"  # 10 of 20: [29.9, 70.1]
    assert cells[6] == "6.2"
