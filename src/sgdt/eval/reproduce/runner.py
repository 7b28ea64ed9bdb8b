"""The job runner: a study is a list of jobs (collect expert data, train or fine-tune a GCDT,
evaluate it on held-out episodes, evaluate the planner), each with a key naming everything its
result depends on. A job's result is its record, DIR/work/<key>.json, written atomically when
the job ends, so a rerun after an interruption skips what is done (and a training job resumes
from its last checkpoint). A shipped checkpoint stands in for its training job when its
recorded data hashes and training config are the job's."""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from sgdt.data import data_dir
from sgdt.eval import table2
from sgdt.eval.reproduce.profiles import PERTURB, Profile
from sgdt.io import atomic_write_text, sha256_file
from sgdt.parallel import run_jobs
from sgdt.symbolic.splits import RESERVED, evaluation_seeds

JUDGED_BY = "strict"
"""The success check an evaluation's record was judged by (sgdt.sim.success), part of its key:
records judged by an earlier check are run again, not mixed in."""

COST = {"collect": 0.3, "train": 0.08, "evaluate": 0.6, "planner": 30.0}
"""Seconds per unit of each kind of job on 2 cores, for the first estimate of the time left
(then scaled by what the finished jobs really took)."""


@dataclass
class Job:
    key: str  # its result file: DIR/work/<key>.json
    kind: str  # collect, train, evaluate, planner
    size: float  # units of COST[kind]
    run: Callable[[], Any]

    @property
    def estimate(self) -> float:
        return COST[self.kind] * self.size


class Runner:
    """Runs jobs once: a finished job's result is read back from its file."""

    def __init__(self, out: Path, profile: Profile, backend=None, progress=None):
        self.out, self.profile, self.backend = out, profile, backend
        self.work = out / "work"
        self.work.mkdir(parents=True, exist_ok=True)
        self.progress = progress  # (job, seconds it took or None if skipped) -> None
        self.spent = {"estimated": 0.0, "actual": 0.0}
        self.touched: set[str] = set()  # the keys of every job this run has named

    def path(self, key: str) -> Path:
        self.touched.add(key)
        return self.work / f"{key}.json"

    def prune(self) -> list[Path]:
        """Move out of DIR/work the records of jobs this run never named and the folders no
        remaining record names (results superseded by another recipe, success check or
        split), into DIR/superseded/<time>/, for the user to delete. Call it after a run of
        every study, or the other studies' results go too. Returns where they went."""
        named = set()
        for key in self.touched:
            path = self.work / f"{key}.json"
            result = json.loads(path.read_text()) if path.is_file() else None
            if isinstance(result, dict) and "path" in result:
                named.add(Path(result["path"]).name)  # its folder, wherever it was recorded
        away = self.out / "superseded" / time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        moved = []
        for path in sorted(self.work.iterdir()):
            stale = (path.name not in named if path.is_dir() else
                     path.suffix == ".json" and path.stem not in self.touched)
            if stale:
                away.mkdir(parents=True, exist_ok=True)
                moved.append(Path(shutil.move(str(path), str(away / path.name))))
        return moved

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
        path = self.path(job.key)
        if path.is_file():
            result = json.loads(path.read_text())
            if not _gone(result):
                if self.progress:
                    self.progress(job, None)
                return _located(result)
            # its files are gone (a fresh clone of committed results keeps the results, not
            # the data and weights): run it again, as collection and training are seeded. The
            # record goes first: a run cut short must not leave it naming half-written files
            # (a training saves its weights every few hundred steps into that folder)
            path.unlink()
        t0 = time.perf_counter()
        result = job.run()
        seconds = time.perf_counter() - t0
        atomic_write_text(path, json.dumps(result, indent=1, default=plain) + "\n")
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
        # the subgoal observation's data have no suffix: the keys of the records written
        # while it was the only observation stay valid
        # ``-x<R>``: drawn passing over the layouts of the first R evaluation seeds of each split
        name = (f"data-{task}-{items}-n{episodes}-s{seed}" + ("" if obs == "subgoal" else f"-{obs}")
                + f"-x{RESERVED}")
        folder = self.work / name

        def run():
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
                candidate = data_dir("checkpoints") / shipped
                if _matches(candidate, data, cfg, init):  # located by Runner.do
                    return {"reused": True, "shipped": shipped,
                            "weights_sha256": _weights_sha(str(candidate))}
            model_cfg = None if init else GCDTConfig(use_goals=use_goals)
            resume = (folder / "training.json").is_file()
            record = train([d["path"] for d in data], folder, cfg, model_cfg, init, resume)
            (folder / "optimizer.safetensors").unlink(missing_ok=True)
            return {"path": str(folder), "reused": False, "final_loss": record["final_loss"],
                    "seconds": record["seconds"]}

        return Job(f"model-{name}-{tag}", "train", steps, run)

    def evaluate(self, checkpoint: str, task: str, items: int, change: int = 0,
                 unseen: bool = False, label: str = "", split: str = "test",
                 layout: Optional[str] = None) -> Job:
        """``checkpoint`` on the profile's episodes of ``split``: the test split to report, the
        validation split to choose by (``layout``: sorting's layout rule)."""
        episodes = self.profile.episodes
        tag = _tag(change, unseen, layout)
        # keyed by the weights it scores: a retrained checkpoint is evaluated again
        key = (f"eval-{label or Path(checkpoint).name}-{_weights_sha(checkpoint)[:10]}-{task}-"
               f"{items}{tag}-n{episodes}-h{self.profile.horizon}-{JUDGED_BY}"
               + ("" if split == "test" else f"-{split}"))

        return Job(key, "evaluate", episodes,
                   lambda: self._held_out(checkpoint, task, items, change, unseen, split,
                                          layout=layout))

    def _held_out(self, checkpoint: str, task: str, items: int, change: int = 0,
                  unseen: bool = False, split: str = "test",
                  layout: Optional[str] = None) -> dict:
        """``checkpoint`` on the profile's episodes of ``split``: its Table 2 column."""
        episodes = self.profile.episodes
        report = table2.evaluate([checkpoint], task, items, episodes,
                                 evaluation_seeds(split).start, backend=self.backend,
                                 change=change, unseen=unseen, h=self.profile.horizon,
                                 monitor=False, layout=layout)  # the paper's Table 2: open loop
        column = report["columns"][0]
        column.pop("episodes")
        return {**column, "weights_sha256": _weights_sha(checkpoint), "task": task,
                "items": items, "change": change, "unseen": unseen, "episodes": episodes,
                "split": split, "seeds": report["seeds"],
                "content_disjoint": report["content_disjoint"],
                **({"layout": layout} if layout else {})}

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

    def score(self, train: Job, task: str, items: int, label: str, change: int = 0,
              unseen: bool = False, split: str = "test", layout: Optional[str] = None) -> Job:
        """The evaluation of what ``train`` trains (as :meth:`evaluate`), keyed by the training
        job (whose key names everything the weights depend on; training is seeded and
        deterministic) rather than by the weights: a finished score stands when the weights
        are gone, so a run's committed results are enough to resume it without its
        checkpoints. ``train`` must have run before the score does."""
        episodes = self.profile.episodes
        tag = _tag(change, unseen, layout)
        key = (f"eval-{train.key}-{task}-{items}{tag}-n{episodes}-h{self.profile.horizon}-"
               f"{JUDGED_BY}" + ("" if split == "test" else f"-{split}"))

        def run():
            checkpoint = self.record(train.key)["path"]
            return {**self._held_out(checkpoint, task, items, change, unseen, split,
                                     layout=layout),
                    "label": label}

        return Job(key, "evaluate", episodes, run)

    def scored(self, collect: list[Job], build: Callable[[list[dict]], Job],
               cells: list[dict]) -> tuple[Optional[dict], list[dict]]:
        """A model trained (or a shipped one reused) on the ``collect`` jobs' data by the job
        ``build`` makes of their results, and its evaluations on ``cells`` (each the keyword
        arguments of :meth:`score` but the training job): (the model's result, None when only
        its scores were needed and it has no record; the cells' results).

        The evaluations are keyed by the training job, so that a clone holding the committed
        records but not the weights neither trains the model nor collects its data again to
        name them, and a checkpoint that a run trained and that was shipped after it keeps the
        evaluations it had. Each records the weights it scored: where the weights are at hand
        and are other ones (a shipped checkpoint replaced), its evaluations run again, and a
        shipped checkpoint's standing in is decided again."""
        rows = [self.record(job.key) for job in collect]
        if None not in rows:
            train = build(rows)
            if not self._forget_replaced(train):
                result = self.record(train.key)
                jobs = [self.score(train, **cell) for cell in cells]
                at_hand = result is not None and not _gone(result)
                if at_hand:
                    self._rescore(jobs, result)
                if at_hand or not any(self.needs(job) for job in jobs):
                    if self.progress:
                        for job in [*collect, *([train] if result is not None else [])]:
                            self.progress(job, None)
                    return result, [self.do(job) for job in jobs]
        rows = [self.do(job) for job in collect]
        train = build(rows)
        self._forget_replaced(train)
        result = self.do(train)
        jobs = [self.score(train, **cell) for cell in cells]
        self._rescore(jobs, result)
        return result, [self.do(job) for job in jobs]

    def _forget_replaced(self, train: Job) -> bool:
        """Remove ``train``'s record when it is a shipped checkpoint's standing in and the
        shipped weights are no longer the ones it recorded (whether it still stands in is
        decided again); True if it did."""
        result = self.record(train.key)
        return bool(result and result.get("reused")) and \
            self._forget_other_weights(train.key, _weights_sha(result["path"]))

    def _rescore(self, jobs: list[Job], model: dict) -> None:
        """Remove the records of the evaluations that scored other weights than ``model``'s
        (which are at hand), so that they run again."""
        weights = _weights_sha(model["path"])
        for job in jobs:
            self._forget_other_weights(job.key, weights)

    def _forget_other_weights(self, key: str, weights: str) -> bool:
        """Remove the record of ``key`` when it names weights other than ``weights`` (one that
        names none stands); True if it did."""
        result = self.record(key)
        if result is not None and result.get("weights_sha256") not in (None, weights):
            self.path(key).unlink()
            return True
        return False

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
        jobs = self.trained_and_scored_jobs
        keys = [jobs(spec)[0].key for spec in specs]
        if len(set(keys)) < len(keys):
            raise ValueError("two specs share a training job: their workers would both train it")
        self.touched.update(keys)  # a worker trains some of them: named by this run all the same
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


def _tag(change: int, unseen: bool, layout: Optional[str]) -> str:
    """An evaluation key's part for its changed items and its sorting layout (none: the
    keys of the records written before either existed)."""
    return (f"-change{change}{'u' if unseen else ''}" if change else "") \
        + (f"-{layout}" if layout else "")


def _gone(result: Any) -> bool:
    """Whether a finished job's result names files that no longer exist."""
    return (isinstance(result, dict) and "path" in result and "shipped" not in result
            and not Path(result["path"]).exists())


def _located(result: Any) -> Any:
    """A reused shipped checkpoint's result names it (``shipped``), not a path: its path is
    where this install keeps ``checkpoints/``, not where the run that recorded it did (another
    clone, a worktree, a wheel)."""
    if isinstance(result, dict) and "shipped" in result:
        result = {**result, "path": str(data_dir("checkpoints") / result["shipped"])}
    return result


def _weights_sha(checkpoint: str) -> str:
    return sha256_file(Path(checkpoint) / "model.safetensors")


def plain(value):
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
