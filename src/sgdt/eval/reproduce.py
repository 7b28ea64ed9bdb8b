"""`sgdt reproduce`: the paper's tables and its few-shot figure from one command.

Every study is a list of jobs (collect expert data, train or fine-tune a GCDT, evaluate it on
held-out episodes, evaluate the planner); each job's result is a file under ``DIR/work``,
written atomically when the job ends, so a rerun after an interruption skips what is done
(and a training job resumes from its last checkpoint). A shipped checkpoint stands in for
its training job when its recorded data hashes and training config are the job's.

Profiles: ``smoke`` runs every path on tiny sizes (its numbers mean nothing); ``paper`` uses
the shipped recipes and 100 held-out episodes per cell, and writes the committed results.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

from sgdt.errors import InputError
from sgdt.eval import paper

STUDIES = ("table1", "table2", "zero_shot", "changed_items", "cross_task")
HELD_OUT = 10000  # first held-out seed: every training seed is below it

# the expert's perturbations of the shipped recipes (checkpoints/retrain*.sh)
PERTURB = dict(noise=0.005, detour=0.15, hesitate=0.08, miss=0.3)


@dataclass(frozen=True)
class Profile:
    name: str
    episodes: int
    """Held-out episodes per evaluation cell."""
    collect: int
    """Expert episodes per task and size for a pre-training recipe (the default's: 150)."""
    steps: int
    """Pre-training steps (the default's recipe: 6000)."""
    finetune_steps: int
    """Fine-tuning steps per few-shot point at most, lr 3e-4 from the pre-trained model."""
    samples: tuple[int, ...]
    """Few-shot fine-tuning sample counts (episodes of the new task)."""
    finetune_seeds: tuple[int, ...]
    """Fine-tuning seeds per few-shot point."""
    steps_per_sample: int = 0
    """Fine-tuning steps per new-task episode, up to ``finetune_steps`` (0: always
    ``finetune_steps``): every point makes as many passes over its episodes. Long fine-tunes
    overfit the few episodes: with 3000 steps on one grocery episode (and one replayed),
    checkpoints/default fell from 3 % physical success (94.9 % by the paper's metric) to 0 %
    (39-41 %). The paper profile's 25 (500 steps at 20 samples) was chosen on validation
    episodes (seeds 20000-20049, not the held-out 10000-10099): 20 grocery episodes from
    checkpoints/default reached 96 / 84 % physical success (fine-tuning seeds 0 / 1) after
    500 steps, 90 / 86 % after 1000 and 90 / 76 % after 3000."""
    replay: int = 1
    """Episodes of the pre-training task replayed per new-task episode in a few-shot
    fine-tune (0: the new task's alone). On 20 grocery episodes from checkpoints/default (3000
    steps, 50 held-out episodes): 64 % physical success alone, 92 % with 20 sandwich episodes
    replayed; on 20 sandwich episodes from checkpoints/grocery-pretrained, 84 % and 98 %.
    Without them the tool reaches its subgoal but does not land, and runs out of steps."""
    table1: dict = field(default_factory=dict)
    """Planner problems per task, by decoding."""
    adapters: tuple[str, ...] = ("default",)
    """Planner adapters for Table 1 (default: the shipped LoRA; none: the base model)."""
    planner_tasks: tuple[str, ...] = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery")
    """Table 1's tasks."""
    shipped: bool = False
    """Reuse a shipped checkpoint whose recorded data and config match the job's."""
    horizon: int = 20
    """Control steps per subgoal before an evaluation episode is cut short (the env's h)."""


PROFILES = {
    "smoke": Profile("smoke", episodes=2, collect=2, steps=20, finetune_steps=10,
                     samples=(1, 2), finetune_seeds=(0,), steps_per_sample=6,
                     table1={"state": 1}, horizon=1, planner_tasks=("sandwich-5",)),
    "paper": Profile("paper", episodes=100, collect=150, steps=6000, finetune_steps=3000,
                     samples=(1, 5, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100),
                     finetune_seeds=(0, 1), steps_per_sample=25,
                     table1={"state": 20, "free": 5, "grammar": 5},
                     adapters=("default", "none"), shipped=True),
}

# seconds per unit on 2 cores, for the first estimate of the time left (then scaled by what
# the finished jobs really took)
COST = {"collect": 0.3, "train": 0.08, "evaluate": 0.6, "planner": 30.0}


@dataclass
class Job:
    key: str  # its result file: DIR/work/<key>.json
    kind: str  # collect, train, evaluate, planner
    size: float  # units of COST[kind]
    run: Callable[[], Any]

    @property
    def estimate(self) -> float:
        return COST[self.kind] * self.size


def finetune_steps(p: Profile, n: int) -> int:
    """A few-shot point's fine-tuning steps for ``n`` new-task episodes."""
    return min(p.finetune_steps, p.steps_per_sample * n) if p.steps_per_sample \
        else p.finetune_steps


class Runner:
    """Runs jobs once: a finished job's result is read back from its file."""

    def __init__(self, out: Path, profile: Profile, backend=None, progress=None):
        self.out, self.profile, self.backend = out, profile, backend
        self.work = out / "work"
        self.work.mkdir(parents=True, exist_ok=True)
        self.progress = progress  # (job, seconds it took or None if skipped) -> None
        self.spent = {"estimated": 0.0, "actual": 0.0}

    def path(self, key: str) -> Path:
        return self.work / f"{key}.json"

    def record(self, key: str) -> Any:
        """A finished job's result as recorded (None before it has run), not reported as
        progress; it may name files that are gone."""
        path = self.path(key)
        return _located(json.loads(path.read_text())) if path.is_file() else None

    def needs(self, job: Job) -> bool:
        """Whether ``do(job)`` would run it: no result yet, or the files it names are gone."""
        result = self.record(job.key)
        return result is None or _gone(result)

    def do(self, job: Job) -> Any:
        """The job's result: read back when it has run before and the files it names (a
        dataset, a checkpoint; not a shipped one) are there, else run now (its record is
        overwritten)."""
        from sgdt.io import atomic_write_text

        path = self.path(job.key)
        if path.is_file():
            result = json.loads(path.read_text())
            if not _gone(result):
                if self.progress:
                    self.progress(job, None)
                return _located(result)
            # its files are gone (a fresh clone of committed results keeps the results, not
            # the data and weights): run it again, as collection and training are seeded
        t0 = time.perf_counter()
        result = job.run()
        seconds = time.perf_counter() - t0
        atomic_write_text(path, json.dumps(result, indent=1, default=_plain) + "\n")
        # a shipped checkpoint standing in for a training job was done before: its 0 s would
        # tell the time estimate that training is free
        reused = isinstance(result, dict) and result.get("reused") is True
        if not reused:
            self.spent["estimated"] += job.estimate
            self.spent["actual"] += seconds
        if self.progress:
            self.progress(job, None if reused else seconds)
        return _located(result)

    # -- the building blocks ---------------------------------------------------------------
    def data(self, task: str, items: int, episodes: int, seed: int,
             obs: Optional[str] = None) -> Job:
        """Perturbed expert episodes (seeds seed..seed+episodes-1), as the shipped recipes,
        recording the ``obs`` state (default: the default observation)."""
        from sgdt.gcdt.dataset import collect
        from sgdt.sim.encoder import DEFAULT_OBS

        obs = obs or DEFAULT_OBS
        # "subgoal" data have no suffix: it was the only observation when runs began
        name = f"data-{task}-{items}-n{episodes}-s{seed}" + ("" if obs == "subgoal" else f"-{obs}")
        folder = self.work / name

        def run():
            import shutil

            shutil.rmtree(folder, ignore_errors=True)  # a half-written one from a killed run
            meta = collect(task, items, episodes, seed, PERTURB["noise"], folder,
                           detour=PERTURB["detour"], hesitate=PERTURB["hesitate"],
                           miss=PERTURB["miss"], backend=self.backend, obs=obs)
            return {"path": str(folder), "sha256": meta["sha256"], "kept": meta["kept"]}

        return Job(name, "collect", episodes, run)

    def model(self, name: str, data: list[dict], steps: int, *, init: Optional[str] = None,
              lr: float = 6e-4, seed: int = 0, use_goals: bool = True,
              shipped: Optional[str] = None) -> Job:
        """A GCDT trained on ``data`` (results of :meth:`data`) in DIR/work/<name>, or the
        ``shipped`` checkpoint when it was trained on the very same data with this config."""
        from sgdt.gcdt.model import GCDTConfig
        from sgdt.gcdt.train import TrainConfig, train

        cfg = TrainConfig(steps=steps, lr=lr, seed=seed)
        # the key names everything the weights depend on: another profile, other data or
        # another config is another job (and another folder), never a stale result
        recipe = json.dumps({"data": [d["sha256"] for d in data], "train": asdict(cfg),
                             "init": _weights_sha(init) if init else None,
                             "use_goals": use_goals}, sort_keys=True)
        tag = hashlib.sha256(recipe.encode()).hexdigest()[:10]
        folder = self.work / f"{name}-{tag}"

        def run():
            if shipped and self.profile.shipped:
                from sgdt.data import data_dir

                candidate = data_dir("checkpoints") / shipped
                if _matches(candidate, data, cfg, init):
                    return {"reused": True, "shipped": shipped}  # located by Runner.do
            model_cfg = None if init else GCDTConfig(use_goals=use_goals)
            resume = (folder / "training.json").is_file()
            record = train([d["path"] for d in data], folder, cfg, model_cfg, init, resume)
            (folder / "optimizer.safetensors").unlink(missing_ok=True)
            return {"path": str(folder), "reused": False, "final_loss": record["final_loss"],
                    "seconds": record["seconds"]}

        return Job(f"model-{name}-{tag}", "train", steps, run)

    def evaluate(self, checkpoint: str, task: str, items: int, change: int = 0,
                 unseen: bool = False, label: str = "") -> Job:
        episodes = self.profile.episodes
        tag = f"-change{change}{'u' if unseen else ''}" if change else ""
        # keyed by the weights it scores: a retrained checkpoint is evaluated again
        key = (f"eval-{label or Path(checkpoint).name}-{_weights_sha(checkpoint)[:10]}-{task}-"
               f"{items}{tag}-n{episodes}-h{self.profile.horizon}")

        return Job(key, "evaluate", episodes,
                   lambda: self._held_out(checkpoint, task, items, change, unseen))

    def _held_out(self, checkpoint: str, task: str, items: int, change: int = 0,
                  unseen: bool = False) -> dict:
        """``checkpoint`` on the profile's held-out episodes: its Table 2 column."""
        from sgdt.eval.table2 import evaluate

        episodes = self.profile.episodes
        report = evaluate([checkpoint], task, items, episodes, HELD_OUT, backend=self.backend,
                          change=change, unseen=unseen, h=self.profile.horizon)
        column = report["columns"][0]
        column.pop("episodes")
        return {**column, "task": task, "items": items, "change": change, "unseen": unseen,
                "episodes": episodes}

    def given(self, collect: list[Job], build: Callable[[list[dict]], list[Job]]
              ) -> tuple[list[dict], list[Job]]:
        """The results of the ``collect`` jobs and the jobs ``build`` makes of them. Their
        recorded hashes are enough to name those jobs; the episodes are collected (again, when
        a clone of committed results has their records only) just when one of them has to run.
        """
        rows = [self.record(job.key) for job in collect]
        if None not in rows and not any(self.needs(job) for job in build(rows)):
            for job in collect:
                if self.progress:
                    self.progress(job, None)
            return rows, build(rows)
        rows = [self.do(job) for job in collect]
        return rows, build(rows)

    def score(self, train: Job, task: str, items: int, label: str) -> Job:
        """The held-out evaluation of what ``train`` trains, keyed by the training job (whose
        key names everything the weights depend on; training is seeded and deterministic)
        rather than by the weights: a finished score stands when the weights are gone, so a
        run's committed results are enough to resume it without its checkpoints."""
        episodes = self.profile.episodes
        key = f"eval-{train.key}-{task}-{items}-n{episodes}-h{self.profile.horizon}"

        def run():
            checkpoint = self.record(train.key)["path"]
            return {**self._held_out(checkpoint, task, items), "label": label}

        return Job(key, "evaluate", episodes, run)

    def trained_and_scored_jobs(self, spec: dict) -> tuple[Job, Job]:
        """A spec's training job and its score (see :meth:`trained_and_scored`)."""
        train = self.model(**spec["model"])
        return train, self.score(train, **spec["score"])

    def trained_and_scored(self, specs: list[dict]) -> list[dict]:
        """Train and score each spec (``model``: the arguments of :meth:`model`, ``score``:
        those of :meth:`score` after the training job); returns the scores in spec order.

        Specs must not share a training job. Each unscored spec trains and scores in one
        worker process of a local ``--workers N`` backend, one torch thread each: small GCDTs
        train faster as N one-thread processes than as one N-thread process. Elsewhere (one
        worker, or Ray, whose nodes may not share this folder) they run here in turn, their
        episodes on the backend. Progress is reported per spec when its score is written."""
        from sgdt.parallel import run_jobs

        jobs = self.trained_and_scored_jobs
        keys = [jobs(spec)[0].key for spec in specs]
        if len(set(keys)) < len(keys):
            raise ValueError("two specs share a training job: their workers would both train it")
        pending = [spec for spec in specs if self.needs(jobs(spec)[1])]
        backend = self.backend
        parallel = (len(pending) > 1 and backend is not None and backend.kind == "local"
                    and backend.workers > 1)
        if parallel:
            clock = [time.perf_counter()]
            # what each worker will run (a fine-tune finished before its score was is not
            # trained again, nor booked as work done now)
            todo = iter([[job for job in jobs(spec) if self.needs(job)] for spec in pending])

            def finished() -> None:  # in spec order; the wall time since the last one
                ran = next(todo)
                now = time.perf_counter()
                share = (now - clock[0]) / sum(job.estimate for job in ran)
                clock[0] = now
                for job in ran:
                    self.spent["estimated"] += job.estimate
                    self.spent["actual"] += share * job.estimate
                    if self.progress:
                        self.progress(job, share * job.estimate)

            run_jobs(_train_and_score, pending, (self.out, self.profile), backend, finished)
        scores = []
        for spec in specs:
            train, score = jobs(spec)
            if parallel and spec in pending:  # reported as it finished
                scores.append(self.record(score.key))
                continue
            if self.needs(score):
                self.do(train)
            elif self.progress:  # its score stands for its training: done before, too
                self.progress(train, None)
            scores.append(self.do(score))
        return scores


def _train_and_score(shared: tuple, spec: dict) -> dict:
    """A worker's job: one spec of :meth:`Runner.trained_and_scored`, written to the run's
    folder (each spec writes its own result files)."""
    out, profile = shared
    runner = Runner(out, profile)
    train, score = runner.trained_and_scored_jobs(spec)
    if runner.needs(score):
        runner.do(train)
    return runner.do(score)


def _gone(result: Any) -> bool:
    """Whether a finished job's result names files that no longer exist."""
    return (isinstance(result, dict) and "path" in result and "shipped" not in result
            and not Path(result["path"]).exists())


def _located(result: Any) -> Any:
    """A reused shipped checkpoint's result names it (``shipped``), not a path: its path is
    where this install keeps ``checkpoints/``, not where the run that recorded it did (another
    clone, a worktree, a wheel)."""
    if isinstance(result, dict) and "shipped" in result:
        from sgdt.data import data_dir

        result = {**result, "path": str(data_dir("checkpoints") / result["shipped"])}
    return result


def _weights_sha(checkpoint: str) -> str:
    from sgdt.planner.backend import _sha256

    return _sha256(Path(checkpoint) / "model.safetensors")


def _plain(value):
    """JSON for numpy scalars and tuples in results."""
    try:
        return value.item()
    except AttributeError:
        raise TypeError(f"{type(value).__name__} is not JSON") from None


def _matches(shipped: Path, data: list[dict], cfg, init: Optional[str]) -> bool:
    """Whether ``shipped`` was trained on exactly ``data`` with ``cfg`` (and ``init``)."""
    record_path = shipped / "training.json"
    if not record_path.is_file():
        return False
    record = json.loads(record_path.read_text())
    same_data = record.get("data_sha256") == [d["sha256"] for d in data]
    same_cfg = all(record.get("train", {}).get(k) == v for k, v in asdict(cfg).items()
                   if k not in ("checkpoint_every", "threads"))
    same_init = (record.get("init") is None) == (init is None)
    return same_data and same_cfg and same_init and record.get("step") == cfg.steps


# -- the studies ----------------------------------------------------------------------------
def _sandwich_data(r: Runner, obs: Optional[str] = None) -> list[Job]:
    """The default checkpoint's recipe's data jobs: 5, 6 and 8 items."""
    return [r.data("sandwich", n, r.profile.collect, seed, obs=obs)
            for n, seed in ((5, 0), (6, 1000), (8, 2000))]


def _default(r: Runner) -> dict:
    """The default checkpoint (the shipped one when it matches the recipe)."""
    _, [model] = r.given(_sandwich_data(r), lambda rows: [
        r.model("default", rows, r.profile.steps, shipped="default")])
    return r.do(model)


def table2(r: Runner) -> dict:
    """Both observations, each trained on the same episodes with and without goal tokens:
    the default one ("with", "without") and the other ("<other>_obs_with", ...)."""
    from sgdt.sim.encoder import DEFAULT_OBS

    other = _other_obs(DEFAULT_OBS)
    p = r.profile
    models = {"with": _default(r)}
    for obs in (DEFAULT_OBS, other):
        for goals in (True, False):
            if obs != DEFAULT_OBS or not goals:  # that one is the default checkpoint
                name = f"{obs}-obs-{'with' if goals else 'without'}-subgoals"
                _, [model] = r.given(_sandwich_data(r, obs), lambda rows: [
                    r.model(name, rows, p.steps, use_goals=goals)])
                models[_column(obs, goals, DEFAULT_OBS)] = r.do(model)
    labels = {k: "default" if k == "with" else Path(ck["path"]).name for k, ck in models.items()}
    ours = {str(n): {k: r.do(r.evaluate(ck["path"], "sandwich", n, label=labels[k]))
                     for k, ck in models.items()} for n in (5, 6, 8)}
    # objects the model has never seen (three of the recipe's foods swapped for unseen ones):
    # the case where the two observations could part, for choosing the default
    unseen = {str(n): {k: r.do(r.evaluate(models[k]["path"], "sandwich", n, change=3,
                                          unseen=True, label=labels[k]))
                       for k in ("with", _column(other, True, DEFAULT_OBS))} for n in (5, 6)}
    return {"paper": paper.TABLE2, "default_obs": DEFAULT_OBS, "ours": ours,
            "unseen_3": unseen, "observation": choose_observation(ours, unseen, DEFAULT_OBS)}


def _column(obs: str, goals: bool, default: str) -> str:
    """Table 2's key of ``obs`` with or without goal tokens: "with" / "without" for the
    default observation, "<obs>_obs_with" / "<obs>_obs_without" for the other."""
    column = "with" if goals else "without"
    return column if obs == default else f"{obs}_obs_{column}"


def _other_obs(obs: str) -> str:
    from sgdt.sim.encoder import OBS_DIMS

    [other] = [o for o in OBS_DIMS if o != obs]
    return other


def choose_observation(table: dict, unseen: dict, default: str) -> dict:
    """Which observation the rule picks from Table 2's cells and the unseen foods' (goal tokens
    on; ``default`` is the one in the "with" columns): the paper's state if its physical
    success is as high as the subgoal observation's in every cell and it takes no more steps
    on average over them; the subgoal observation (the incumbent before the paper's state
    existed) otherwise."""
    key = {obs: _column(obs, True, default) for obs in ("paper", "subgoal")}
    paper, subgoal = key["paper"], key["subgoal"]
    cells = [(f"{n} items", row) for n, row in table.items()] + \
        [(f"{n} items, 3 unseen foods", row) for n, row in unseen.items()]
    short = [f"{name}: {row[paper]['success_rate']:.0f} % against "
             f"{row[subgoal]['success_rate']:.0f} %" for name, row in cells
             if row[paper]["success_rate"] < row[subgoal]["success_rate"]]
    steps = {obs: sum(row[key[obs]]["mean_steps"] for _, row in cells) / len(cells)
             for obs in ("paper", "subgoal")}
    pick = "paper" if not short and steps["paper"] <= steps["subgoal"] else "subgoal"
    return {"pick": pick, "default": default, "agrees": pick == default,
            "paper_state_short": short, "mean_steps": steps}


def zero_shot(r: Runner) -> dict:
    p = r.profile
    _, [model] = r.given([r.data("sandwich", n, p.collect, seed)
                          for n, seed in ((5, 0), (6, 1000))],
                         lambda rows: [r.model("zero-shot-5-6", rows, p.steps,
                                               shipped="zero-shot-5-6")])
    ck = r.do(model)
    return {"paper": paper.ZERO_SHOT,
            "ours": {"trained_on": [5, 6], "evaluated_on": 8,
                     **r.do(r.evaluate(ck["path"], "sandwich", 8, label="zero-shot-5-6"))}}


def changed_items(r: Runner) -> dict:
    from sgdt.symbolic.problems import generate

    default = _default(r)
    ours: dict = {"known": {}, "unseen": {}}
    for kind in ("known", "unseen"):
        for n in (5, 6):
            row = ours[kind].setdefault(str(n), {})
            for k in (1, 2, 3):
                try:
                    generate("sandwich", items=n, change=k, seed=HELD_OUT, unseen=kind == "unseen")
                except InputError as exc:  # a 6-item recipe has only two known foods outside
                    row[str(k)] = {"impossible": str(exc)}
                    continue
                row[str(k)] = r.do(r.evaluate(default["path"], "sandwich", n, change=k,
                                              unseen=kind == "unseen", label="default"))
    return {"paper": paper.CHANGED_ITEMS, "ours": ours}


def cross_task(r: Runner) -> dict:
    p = r.profile
    default = _default(r)
    _, [model] = r.given([r.data("grocery", 6, 3 * p.collect, 4000)],
                         lambda rows: [r.model("grocery-pretrained", rows, p.steps,
                                               shipped="grocery-pretrained")])
    pre = r.do(model)
    directions = (("sandwich_to_grocery", default, "grocery", 6, 3000, ("sandwich", 5, 0)),
                  ("grocery_to_sandwich", pre, "sandwich", 5, 5000, ("grocery", 6, 4000)))
    ours: dict = {direction[0]: {} for direction in directions}
    data, specs = {}, []
    # the goal's point (20 samples) trains first in both directions, so that a run cut short
    # has answered it; then the others, smallest first (all data is collected before: minutes)
    order = sorted(p.samples, key=lambda n: (n != 20, n))
    for n in order:
        for direction, base, task, items, seed0, source in directions:
            # replayed episodes: the first of each pre-training set (the same seeds, so the
            # same episodes the base model was trained on)
            collect = [r.data(task, items, n, seed0)] + \
                ([r.data(source[0], source[1], p.replay * n, source[2])] if p.replay else [])

            def point(rows: list[dict]) -> list[dict]:
                return [{"model": {"name": f"{direction}-n{n}-seed{s}", "data": rows,
                                   "steps": finetune_steps(p, n), "init": base["path"],
                                   "lr": 3e-4, "seed": s},
                         "score": {"task": task, "items": items,
                                   "label": f"{direction}-n{n}-seed{s}"}}
                        for s in p.finetune_seeds]

            # the data's hashes name the point's jobs; its episodes are needed only to train
            rows, _ = r.given(collect, lambda rows: [r.trained_and_scored_jobs(spec)[1]
                                                     for spec in point(rows)])
            data[direction, n] = rows
            specs += point(rows)
    for direction, base, task, items, _, _ in directions:
        zero = r.do(r.evaluate(base["path"], task, items, label=f"{direction}-base"))
        ours[direction]["0"] = {"runs": [zero["success_rate"]], "mean": zero["success_rate"],
                                "paper_metric": [zero["subgoal_rate"]]}
    results = iter(r.trained_and_scored(specs))
    for n in order:
        for direction, *_ in directions:
            scores = [next(results) for _ in p.finetune_seeds]
            runs = [s["success_rate"] for s in scores]
            few, *replayed = data[direction, n]  # (episodes kept: a stalled one is dropped)
            ours[direction][str(n)] = {"runs": runs, "mean": sum(runs) / len(runs),
                                       "spread": [min(runs), max(runs)],
                                       "paper_metric": [s["subgoal_rate"] for s in scores],
                                       "kept": few["kept"],
                                       "replayed": replayed[0]["kept"] if replayed else 0}
    for direction in ours:  # the report's points in sample order
        ours[direction] = dict(sorted(ours[direction].items(), key=lambda kv: int(kv[0])))
    return {"paper": paper.CROSS_TASK, "ours": ours}


def table1(r: Runner) -> dict:
    from sgdt.eval.table1 import evaluate_planner

    def run(decoding: str, adapter: str, problems: int) -> dict:
        report = evaluate_planner(list(r.profile.planner_tasks), problems, HELD_OUT,
                                  [decoding], adapter=adapter, backend=r.backend)
        return {"models": report["models"], "rows": report["rows"]}

    rows = []
    for adapter in r.profile.adapters:
        for decoding, problems in r.profile.table1.items():
            job = Job(f"planner-{adapter}-{decoding}-n{problems}", "planner",
                      len(r.profile.planner_tasks) * problems,
                      lambda d=decoding, a=adapter, n=problems: run(d, a, n))
            rows += r.do(job)["rows"]
    return {"paper": paper.TABLE1, "ours": rows}


RUNNERS = {"table1": table1, "table2": table2, "zero_shot": zero_shot,
           "changed_items": changed_items, "cross_task": cross_task}


def reproduce(out: Path, profile: str = "smoke", only: Optional[list[str]] = None,
              backend=None, progress=None) -> dict:
    """Run the studies (all, or ``only``) and write DIR/report.json, report.md and
    cross-task.png; returns the report."""
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; choose {' or '.join(PROFILES)}")
    studies = list(only or STUDIES)
    unknown = [s for s in studies if s not in RUNNERS]
    if unknown:
        raise InputError(f"unknown stud{'ies' if len(unknown) > 1 else 'y'} "
                         f"{', '.join(unknown)}; known: {', '.join(STUDIES)}")
    out = Path(out).resolve()  # results name absolute paths: a resume may start elsewhere
    runner = Runner(out, PROFILES[profile], backend, progress)
    t0 = time.perf_counter()
    report: dict = {"profile": asdict(PROFILES[profile])}
    previous = out / "report.json"
    before = 0.0
    if previous.is_file():  # studies run before (another --only) stay in the report
        old = json.loads(previous.read_text())
        if old.get("profile", {}).get("name") == profile:
            before = float(old.get("seconds", 0.0))
            # a Table 2 from before the default observation was named has other columns
            report.update({k: v for k, v in old.items() if k in STUDIES
                           and (k != "table2" or "default_obs" in v)})
    for study in studies:
        report[study] = RUNNERS[study](runner)
    # the runs that wrote this report, added up (a resumed or --readme run adds its own)
    report["seconds"] = round(before + time.perf_counter() - t0, 1)
    write(out, report)
    return report


def plan_jobs(profile: str, only: Optional[list[str]] = None) -> float:
    """A first estimate (s) of the whole run, before any job has run."""
    p = PROFILES[profile]
    studies = set(only or STUDIES)
    train, collect, evals, planner = 0.0, 0.0, 0.0, 0.0
    if studies & {"table2", "zero_shot", "changed_items", "cross_task"}:
        collect += 3 * p.collect
        train += p.steps
    if "table2" in studies:
        collect += 3 * p.collect
        train += 3 * p.steps
        evals += 16 * p.episodes
    if "zero_shot" in studies:
        train += p.steps
        evals += p.episodes
    if "changed_items" in studies:
        evals += 11 * p.episodes
    if "cross_task" in studies:
        collect += 3 * p.collect + 2 * (1 + p.replay) * sum(p.samples)
        train += p.steps + 2 * len(p.finetune_seeds) * sum(finetune_steps(p, n)
                                                            for n in p.samples)
        evals += 2 * (1 + len(p.samples) * len(p.finetune_seeds)) * p.episodes
    if "table1" in studies:
        planner += len(p.planner_tasks) * sum(p.table1.values()) * len(p.adapters)
    return (collect * COST["collect"] + train * COST["train"] + evals * COST["evaluate"]
            + planner * COST["planner"])


# -- writing --------------------------------------------------------------------------------
def write(out: Path, report: dict) -> None:
    from sgdt.io import atomic_write_text

    figure = out / "cross-task.png"
    atomic_write_text(out / "report.json", json.dumps(report, indent=1, default=_plain) + "\n")
    if "cross_task" in report:
        plot_cross_task(report["cross_task"], figure)
    atomic_write_text(out / "report.md", to_markdown(report, figure.name))


README_BEGIN = "<!-- sgdt reproduce --readme: begin (generated from report.json; do not edit) -->"
README_END = "<!-- sgdt reproduce --readme: end -->"


def update_readme(readme: Path, report: dict, figure: str) -> None:
    """Rewrite the part of ``readme`` between README_BEGIN and README_END from ``report``
    (headings one level down, the figure at ``figure``, relative to the README)."""
    from sgdt.io import atomic_write_text

    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise InputError(f"{readme} has no generated section: add the lines {README_BEGIN!r} "
                         f"and {README_END!r} where it goes", source=str(readme))
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    body = to_markdown(report, figure).replace("\n## ", "\n### ").replace(
        "# The paper's studies, reproduced\n", "", 1)
    atomic_write_text(readme, f"{head}{README_BEGIN}\n{body.strip()}\n{README_END}{tail}")


def plot_cross_task(study: dict, path: Path) -> None:
    """Our few-shot curves (mean and spread over fine-tuning seeds) and the paper's points,
    in the manner of the paper's figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sgdt.io import atomic_write_bytes

    fig, ax = plt.subplots(figsize=(7, 4.4), dpi=120)
    styles = {"sandwich_to_grocery": ("tab:blue", "o", "Grocery packing (from sandwich)"),
              "grocery_to_sandwich": ("tab:red", "s", "Sandwich making, 5 items (from grocery)")}
    for direction, (color, marker, label) in styles.items():
        ours = study["ours"].get(direction, {})
        xs = sorted(int(n) for n in ours)
        if xs:
            mean = [ours[str(n)]["mean"] for n in xs]
            lo = [min(ours[str(n)]["runs"]) for n in xs]
            hi = [max(ours[str(n)]["runs"]) for n in xs]
            ax.plot(xs, mean, color=color, marker=marker, label=f"ours: {label}")
            ax.fill_between(xs, lo, hi, color=color, alpha=0.15)
        paper = study["paper"][direction]
        px = sorted(int(n) for n in paper)
        ax.plot(px, [paper[str(n)] for n in px], color=color, marker=marker, linestyle="--",
                alpha=0.5, mfc="none", label=f"paper: {label}")
    ax.set_xlabel("Fine-tuning samples (episodes of the new task)")
    ax.set_ylabel("Physical success (%)\n(paper: task success rate)")
    ax.set_xlim(-2, 102)
    ax.set_ylim(0, 102)
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def _pct(x: Optional[float]) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f} %"


def _cell(result: dict) -> str:
    if "impossible" in result:
        return "cannot be built"
    lo, hi = result["success_ci95"]
    return (f"{result['success_rate']:.1f} % [{lo:.1f}, {hi:.1f}] "
            f"(paper's metric {result['subgoal_rate']:.1f} %)")


OBS_TEXT = {"paper": "the paper's state", "subgoal": "the subgoal observation"}


def _observation_lines(table2: dict) -> list[str]:
    unseen, choice = table2["unseen_3"], table2["observation"]
    default = table2["default_obs"]
    other = _other_obs(default)
    cells = "; ".join(f"{n} items, {OBS_TEXT[default]} {_cell(row['with'])}, "
                      f"{OBS_TEXT[other]} {_cell(row[_column(other, True, default)])}"
                      for n, row in unseen.items())
    steps = choice["mean_steps"]
    mean = (f"{steps['paper']:.1f} steps on average over these cells against "
            f"{steps['subgoal']:.1f}")
    if choice["pick"] == "paper":
        verdict = f"The paper's state does at least as well with goal tokens in every cell ({mean})"
    else:
        verdict = ("The paper's state does not do at least as well with goal tokens ("
                   + ("; ".join(choice["paper_state_short"]) or "no cell lower in success")
                   + f"; {mean})")
    verdict += (f", so {OBS_TEXT[choice['pick']]} is the default, as shipped." if choice["agrees"]
                else f": the rule picks {OBS_TEXT[choice['pick']]}, but the shipped default "
                f"reads {OBS_TEXT[default]}.")
    return [f"With three of the recipe's foods swapped for foods no training episode contains "
            f"(goal tokens on): {cells}. {verdict}", ""]


def to_markdown(report: dict, figure: str = "cross-task.png") -> str:
    p = report["profile"]
    lines = ["# The paper's studies, reproduced", "",
             f"Profile `{p['name']}`: {p['episodes']} held-out episodes per cell (seeds from "
             f"{HELD_OUT}), physical success (items placed as RoCo judges it and no arm in "
             "collision) with 95 % Wilson intervals; the paper's metric (subgoals reached "
             "within 0.1) beside it. The paper reports its metric only."
             + (" Smoke profile: tiny data and training, the numbers mean nothing."
                if p["name"] == "smoke" else ""), ""]
    if "table1" in report:
        lines += ["## Table 1: the planner", "", "Accuracy: plans from the LLM that are "
                  "valid and optimal; replans: mean over all problems (a fallback counts five).",
                  "", "| adapter | decoding | task | problems | ours: accuracy / replans | "
                  "paper |", "|---|---|---|---|---|---|"]
        for row in report["table1"]["ours"]:
            theirs = paper.TABLE1.get(row["task"], {})
            lines.append(f"| {row['adapter']} | {row['decoding']} | {row['task']} | "
                         f"{row['problems']} | {_pct(row['accuracy'])} / "
                         f"{row['avg_replans']:.2f} | {_pct(theirs.get('accuracy'))} / "
                         f"{theirs.get('replans', '-')} |")
        lines.append("")
    if "table2" in report:
        default = report["table2"]["default_obs"]
        other = _other_obs(default)
        lines += ["## Table 2: with and without subgoals", "",
                  "The paper's state holds both tools, every object and the flag, so that the "
                  "subgoal reaches the model only through its goal tokens; the subgoal "
                  "observation holds the tools, the current subgoal's object and target and the "
                  f"flag. The default reads {OBS_TEXT[default]}. Each is trained on the same "
                  "expert episodes with and without goal tokens.", "",
                  "| items | observation | with subgoals | without | paper, with / without | "
                  "steps with subgoals: ours / paper |", "|---|---|---|---|---|---|"]
        for n, row in report["table2"]["ours"].items():
            theirs = paper.TABLE2[n]
            for label, w, wo in ((f"{OBS_TEXT[default]} (default)", "with", "without"),
                                 (OBS_TEXT[other], _column(other, True, default),
                                  _column(other, False, default))):
                lines.append(f"| {n} | {label} | {_cell(row[w])} | {_cell(row[wo])} | "
                             f"{theirs['with']:.2f} % / {theirs['without']:.2f} % | "
                             f"{row[w]['mean_steps']:.1f} / {theirs['length']} |")
        lines.append("")
        if "observation" in report["table2"]:
            lines += _observation_lines(report["table2"])
    if "zero_shot" in report:
        z = report["zero_shot"]["ours"]
        lines += ["## Zero-shot: trained on 5 and 6 items, evaluated on 8", "",
                  f"Ours: {_cell(z)}; paper: {paper.ZERO_SHOT['success']:.2f} %.", ""]
    if "changed_items" in report:
        lines += ["## Changed items", "", "| items | changed | ours, known foods | "
                  "ours, unseen foods | paper |", "|---|---|---|---|---|"]
        ours = report["changed_items"]["ours"]
        for n in ("5", "6"):
            for k in ("1", "2", "3"):
                lines.append(f"| {n} | {k} | {_cell(ours['known'][n][k])} | "
                             f"{_cell(ours['unseen'][n][k])} | "
                             f"{paper.CHANGED_ITEMS[n][k]:.2f} % |")
        lines.append("")
    if "cross_task" in report:
        replay = p.get("replay", 0)
        lines += ["## Few-shot cross-task adaptation", "", f"![cross-task]({figure})", "",
                  "Each point fine-tunes the pre-trained model for "
                  + (f"{p['steps_per_sample']} steps per episode of the new task, at most "
                     f"{p['finetune_steps']}, on that many episodes"
                     if p.get("steps_per_sample") else
                     f"{p['finetune_steps']} steps on that many episodes of the new task")
                  + (f" and {replay} times as many of the pre-training task, replayed"
                     if replay else "") + ". "
                  "Ours: physical success, the mean over fine-tuning seeds (each run in "
                  "brackets), and the paper's metric after the slash; the paper: its metric.", "",
                  "| samples | sandwich → grocery: ours (runs) / paper's metric | paper | "
                  "grocery → sandwich-5: ours (runs) / paper's metric | paper |",
                  "|---|---|---|---|---|"]
        ours, theirs = report["cross_task"]["ours"], paper.CROSS_TASK
        counts = sorted({int(n) for d in ours.values() for n in d})
        for n in counts:
            cells = []
            for d in ("sandwich_to_grocery", "grocery_to_sandwich"):
                got = ours[d].get(str(n))
                runs = ", ".join(f"{x:.0f}" for x in got["runs"]) if got else ""
                metric = sum(got["paper_metric"]) / len(got["paper_metric"]) if got else None
                cells += [f"{_pct(got['mean'])} ({runs}) / {_pct(metric)}" if got else "-",
                          _pct(theirs[d].get(str(n)))]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    if "seconds" in report:
        lines += [f"Wall time: {report['seconds']:.0f} s, added up over the runs that wrote "
                  "this report (a job finished in one is not run again in the next).", ""]
    return "\n".join(lines)
