"""Offline data: perturbed expert trajectories stored as Minari datasets.

Per step: s_t (observation), a_t (action), r_t (the paper's training-stage reward) and,
in the infos, g_t, d_t and the subgoal index. The return-to-go is computed on loading.
r_t = exp(-d_t) / sum_j exp(-d_j) over the steps j of the current subgoal's segment, so
each completed subgoal contributes exactly 1 to the return.

By default an episode that did not finish its plan (cut short at h·L steps) is dropped; with
``keep_failed`` it is kept, ending in a truncation rather than a termination, so the data are
of mixed quality. Its rewards are computed the same way for the subgoals it completed; the
segment of the subgoal it never completed earns nothing (:func:`segment_rewards`), so a failed
episode's return is the number of subgoals it completed, below a finished episode's L.

A dataset lives at ``PATH/sgdt/<name>-v0`` with ``PATH`` a Minari datasets root; its
metadata (task, items, seeds, noise, content hashes) is in ``PATH/sgdt-dataset.json``. Loading
recomputes the hashes from the arrays read, so a changed or corrupted file does not load, and
two collections into one ``PATH`` are refused (:func:`sgdt.io.exclusive`).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sgdt.errors import InputError, ResourceError
from sgdt.io import atomic_write_text, ensure_room, exclusive, pid_alive
from sgdt.parallel import Backend, run_jobs
from sgdt.sim.backend import env_sim
from sgdt.sim.encoder import DEFAULT_OBS, LEGACY_OBS, OBSERVATIONS, goal_dim, obs_dim
from sgdt.sim.expert import Expert
from sgdt.symbolic.problems import generate, random_plan
from sgdt.symbolic.splits import training_seeds
from sgdt.symbolic.tasks import family

META = "sgdt-dataset.json"


@contextmanager
def minari_root(path: Path):
    """Minari finds datasets through $MINARI_DATASETS_PATH: set it for the block only, so a
    library caller's environment is left as it was."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(path).resolve())
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def segment_rewards(d: np.ndarray, subgoal: np.ndarray,
                    completed: int | None = None) -> np.ndarray:
    """The paper's training-stage reward, per subgoal segment (softmax of -d). Only the first
    ``completed`` subgoals (default: all) earn it: the segment of a subgoal an episode never
    completed earns nothing, so each completed subgoal adds exactly 1 to the return and a
    failing episode's return is the subgoals it completed."""
    r = np.zeros_like(d, dtype=np.float64)
    for k in np.unique(subgoal):
        if completed is not None and k >= completed:
            continue
        idx = subgoal == k
        e = np.exp(-d[idx])
        r[idx] = e / e.sum()
    return r.astype(np.float32)


@dataclass(frozen=True)
class Demos:
    """What every expert episode of one collection shares (the ``shared`` of
    :func:`expert_episode`'s jobs; each job is a seed)."""

    task: str
    items: int
    noise: float
    detour: float
    hesitate: float
    miss: float
    obs: str
    parallel: bool = False
    sim: str = "pybullet"
    rocobench: Optional[str] = None


def expert_episode(demos: Demos, seed: int) -> dict:
    """One perturbed expert episode (a job of :func:`sgdt.parallel.run_jobs`)."""
    from sgdt.sim.env import CollabEnv

    task, items, obs, parallel = demos.task, demos.items, demos.obs, demos.parallel

    spec = generate(task, seed=seed, **family(task).take(items=items))
    plan = random_plan(spec, np.random.default_rng(seed))  # valid by construction (tested)
    env = CollabEnv(task=task, problem=spec, plan=plan, check_plan=False, obs=obs,
                    parallel=parallel, sim=demos.sim, rocobench=demos.rocobench)
    obs, info = env.reset(seed=seed)
    expert = Expert(env, noise=demos.noise, detour=demos.detour, seed=seed,
                    hesitate=demos.hesitate, miss=demos.miss)
    observations, actions, goals, dists, index, paid = [obs], [], [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        g, k = info["g"], info["subgoal_index"]
        action = expert.act()
        obs, reward, terminated, truncated, info = env.step(action)
        paid.append(reward)
        observations.append(obs)
        actions.append(action)
        goals.append(g)
        index.append(k)
        dists.append(info["d"] if info["subgoal_index"] == k else 0.0)
    report = env.report()
    env.close()
    d = np.array(dists, np.float32)
    sub = np.array(index, np.int32)
    # steps at once finish out of plan order, so a subgoal's segment of steps is not a stretch
    # of the episode: each completed subgoal earns its 1 at the step it completes instead
    rewards = np.array(paid, np.float32) if parallel else \
        segment_rewards(d, sub, report["subgoals_completed"])
    return {"seed": seed, "observations": np.array(observations, np.float32),
            "actions": np.array(actions, np.float32), "goals": np.array(goals, np.float32),
            "d": d, "subgoal": sub, "rewards": rewards,
            "terminated": bool(terminated), "truncated": bool(truncated),
            "success": bool(report["success"])}


def collect(task: str, items: int, episodes: int, seed: int, noise: float, out: Path,
            detour: float = 0.3, hesitate: float = 0.15, miss: float = 0.3,
            workers: int | None = None,
            progress: Optional[Callable[[], None]] = None, backend=None,
            obs: str = DEFAULT_OBS, keep_failed: bool = False, parallel: bool = False,
            sim: str = "pybullet", rocobench: str | None = None) -> dict:
    """Record ``episodes`` perturbed expert episodes into ``out``: seeds from ``seed`` on,
    passing over any whose layout an evaluation episode has (:mod:`sgdt.symbolic.splits`); the
    episodes run as jobs of ``backend`` (default: ``workers`` local processes) and this
    process writes the dataset, so a cluster's nodes need no shared filesystem. Episodes that
    did not finish their plan are dropped, or with ``keep_failed`` kept (truncated at their
    end; the metadata's ``kept_failed`` counts them). ``parallel``: the expert carries out
    steps of different arms at once where the plan's schedule lets it (cube sorting; the
    metadata says so). ``sim``: the simulator (``rocobench``: RoCoBench's MuJoCo scene from the
    RoCo checkout ``rocobench``: cube sorting and sandwich making so far; the metadata says
    so)."""

    out = Path(out)
    with exclusive(out, "a dataset"):
        return _collect(task, items, episodes, seed, noise, out, detour, hesitate, miss,
                        workers, progress, backend, obs, keep_failed, parallel, sim,
                        None if rocobench is None else str(rocobench))


def content_sha256(episodes: list[dict]) -> str:
    """The dataset's content hash, the one its users key on: observations, actions and goals,
    episode by episode."""
    digest = hashlib.sha256()
    for ep in episodes:
        for key in ("observations", "actions", "goals"):
            digest.update(np.ascontiguousarray(ep[key], np.float32).tobytes())
    return digest.hexdigest()


def arrays_sha256(episodes: list[dict]) -> str:
    """A hash of every array a dataset stores (rewards, distances, subgoal indices and the
    episode ends too), so that no value can change unseen."""
    digest = hashlib.sha256()
    for ep in episodes:
        for key in ARRAYS:
            digest.update(np.ascontiguousarray(ep[key], ARRAYS[key]).tobytes())
    return digest.hexdigest()


ARRAYS = {"observations": np.float32, "actions": np.float32, "goals": np.float32,
          "rewards": np.float32, "d": np.float32, "subgoal": np.int32, "terminations": np.bool_,
          "truncations": np.bool_}


def _collect(task, items, episodes, seed, noise, out, detour, hesitate, miss, workers,
             progress, backend, obs, keep_failed, parallel=False, sim="pybullet",
             rocobench=None) -> dict:
    import minari
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    name = f"sgdt/{task}-{items}-v0"
    if (out / name).exists():
        raise ResourceError(f"a dataset already exists at {out / name}; choose another --out",
                            source=str(out))
    if obs not in OBSERVATIONS:
        raise InputError(f"--obs must be one of {', '.join(OBSERVATIONS)}, not {obs!r}")
    from sgdt.sim.tasks import scene_task

    arms = len(scene_task(task).arms)
    seeds, skipped = training_seeds(task, episodes, seed, **family(task).take(items=items))
    # refused here, before any job, as the env would refuse it
    backend_sim = env_sim(sim)
    backend_sim.check(task, disturb=False, robustness=False, gui=False, parallel=parallel)
    rocobench = backend_sim.assets(rocobench)  # the folder every worker loads
    demos = Demos(task, items, noise, detour, hesitate, miss, obs, parallel, sim, rocobench)
    backend = backend or Backend(workers=workers or min(os.cpu_count() or 1, 2))
    runs = run_jobs(expert_episode, seeds, demos, backend, progress)
    recorded = len(runs)
    if not keep_failed:  # a stalled demonstration teaches stalling, unless its return says so
        runs = [r for r in runs if r["terminated"]]
    if not runs:
        raise ResourceError("no episode completed its plan; lower --noise (or keep the failed "
                            "episodes with --keep-failed)")
    for r in runs:
        r["terminations"] = [False] * (len(r["actions"]) - 1) + [r["terminated"]]
        r["truncations"] = [False] * (len(r["actions"]) - 1) + [r["truncated"]]
    buffers = [EpisodeBuffer(id=k, seed=r["seed"], observations=list(r["observations"]),
                             actions=list(r["actions"]), rewards=list(r["rewards"]),
                             terminations=r["terminations"], truncations=r["truncations"],
                             infos={"g": r["goals"], "d": r["d"], "subgoal": r["subgoal"]})
               for k, r in enumerate(runs)]
    meta = {"dataset_id": name, "task": task, "items": items, "seed": seed,
            "episodes": episodes, "seeds": seeds,
            "held_out_skipped": skipped, "noise": noise, "detour": detour, "hesitate": hesitate,
            "miss": miss, "obs": obs, "sha256": content_sha256(runs),
            "arrays_sha256": arrays_sha256(runs), "recorded": recorded,
            "kept": len(runs), "keep_failed": keep_failed,
            "kept_failed": sum(not r["terminated"] for r in runs),
            "success_rate": sum(r["success"] for r in runs) / len(runs),
            "steps": int(sum(len(r["actions"]) for r in runs)),
            # per kept episode, in order: what a study of the data's quality reads
            "episode_returns": [round(float(r["rewards"].sum()), 4) for r in runs],
            "episode_finished": [bool(r["terminated"]) for r in runs],
            "episode_success": [bool(r["success"]) for r in runs]}
    if arms != 2:  # a two-arm dataset names none, as every one written before three arms
        meta["arms"] = arms
    if parallel:
        meta["parallel"] = True
    if sim != "pybullet":  # a PyBullet dataset names none, as every one written before
        meta["sim"] = sim
    box = spaces.Box(-2.0, 2.0, (obs_dim(obs, arms),), np.float32)
    act = spaces.Box(-2.0, 2.0, (goal_dim(arms),), np.float32)

    # Written in a staging folder and moved into place complete: a run killed or out of disk
    # while writing leaves no dataset that looks whole (a rerun clears stale staging).
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".staging-*"):
        if not pid_alive(stale.name.rsplit("-", 1)[-1]):
            shutil.rmtree(stale, ignore_errors=True)
    staging = out / f".staging-{os.getpid()}"
    raw = sum(np.asarray(r[k]).nbytes for r in runs
              for k in ("observations", "actions", "goals", "rewards", "d", "subgoal"))
    # HDF5 measured here: ~32 kB per episode group plus ~2x the arrays; twice that, to be safe
    ensure_room(out, 4 * raw + 64 * 1024 * len(runs) + (1 << 20), "the dataset")
    try:
        with minari_root(staging), warnings.catch_warnings():  # Minari nags about extras
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            dataset = minari.create_dataset_from_buffers(
                name, buffers, observation_space=box, action_space=act,
                algorithm_name="sgdt scripted expert (perturbed)", author="sgdt",
                description=f"{task} {items} items")
        dataset.storage.update_metadata({"sgdt": meta})  # minari.load_dataset(...).storage
        # the record first, the dataset last: until the dataset is in place a rerun redoes it
        atomic_write_text(out / META, json.dumps(meta, indent=2) + "\n")
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / name, out / name)
    except OSError as exc:  # a full disk; h5py's errors often name no file
        raise ResourceError(f"cannot write the dataset: {exc.strerror or exc}",
                            source=str(out)) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return meta


@dataclass
class Trajectories:
    """Episodes as arrays, ready for training."""

    states: list[np.ndarray]  # (T, S): S = 31 for the paper's state, 13 for the subgoal one
    goals: list[np.ndarray]  # (T, 6)
    actions: list[np.ndarray]  # (T, 6)
    rtg: list[np.ndarray]  # (T,)
    meta: dict

    @property
    def steps(self) -> int:
        return sum(len(a) for a in self.actions)


def load(path: str | Path) -> Trajectories:
    """Read a dataset written by :func:`collect`, checking shapes and dtypes."""
    path = Path(path)
    meta_file = path / META
    if not meta_file.is_file():
        raise ResourceError(f"not an sgdt dataset (no {META})", source=str(path))
    try:
        meta = json.loads(meta_file.read_text())
        name = meta["dataset_id"]
    except (ValueError, KeyError) as exc:
        raise ResourceError(f"corrupted {META}: {exc}", source=str(meta_file)) from None
    import minari

    try:
        with minari_root(path):
            data = minari.load_dataset(name)
            episodes = list(data.iterate_episodes())
    except Exception as exc:
        raise ResourceError(f"cannot read the Minari dataset {name}: {exc}",
                            source=str(path)) from None
    stored = data.storage.metadata.get("sgdt")
    if stored is None:
        raise ResourceError(f"the Minari dataset {name} carries no sgdt metadata (written by "
                            "another tool or an older sgdt); collect it again with sgdt collect",
                            source=str(path))
    if stored.get("sha256") != meta.get("sha256"):
        raise ResourceError(f"{META} does not belong to the Minari dataset beside it (content "
                            "hashes differ)", source=str(path))
    kind = meta.get("obs", LEGACY_OBS)
    if kind not in OBSERVATIONS:
        raise ResourceError(f"unknown observation kind {kind!r} in {META}", source=str(path))
    arms = meta.get("arms", 2)  # datasets of the two-arm tasks name none
    if isinstance(arms, bool) or not isinstance(arms, int) or not 1 <= arms <= 16:
        raise ResourceError(f"bad number of arms {arms!r} in {META}", source=str(path))
    states, goals, actions, rtg = [], [], [], []
    for ep in episodes:
        obs, act = np.asarray(ep.observations), np.asarray(ep.actions)
        g = np.asarray(ep.infos["g"])
        if obs.ndim != 2 or obs.shape[1] != obs_dim(kind, arms) \
                or act.shape[1:] != (goal_dim(arms),) or g.shape[1:] != (goal_dim(arms),) \
                or len(obs) != len(act) + 1 or len(g) != len(act):
            raise ResourceError(f"episode {ep.id}: unexpected shapes obs {obs.shape}, actions "
                                f"{act.shape}, goals {g.shape}", source=str(path))
        if obs.dtype != np.float32 or act.dtype != np.float32:
            raise ResourceError(f"episode {ep.id}: expected float32, got {obs.dtype}/{act.dtype}",
                                source=str(path))
        r = np.asarray(ep.rewards, np.float32)
        states.append(obs[:-1])
        goals.append(g.astype(np.float32))
        actions.append(act)
        rtg.append(np.cumsum(r[::-1])[::-1].astype(np.float32))
    if not states:
        raise ResourceError("the dataset has no episodes", source=str(path))
    _check_hashes(episodes, meta, path)
    return Trajectories(states, goals, actions, rtg, meta)


def _check_hashes(episodes, meta: dict, path: Path) -> None:
    """Recompute the hashes from what was read: a value changed in the HDF5 file does not
    load. Datasets written before the every-array hash carry only the content hash."""
    read = [{"observations": ep.observations, "actions": ep.actions, "goals": ep.infos["g"],
             "rewards": ep.rewards, "d": ep.infos.get("d", ()),
             "subgoal": ep.infos.get("subgoal", ()), "terminations": ep.terminations,
             "truncations": ep.truncations} for ep in episodes]
    if content_sha256(read) != meta.get("sha256") or (
            "arrays_sha256" in meta and arrays_sha256(read) != meta["arrays_sha256"]):
        raise ResourceError("the dataset's arrays do not match the content hash recorded when "
                            "it was written: it was changed or damaged since; collect it again",
                            source=str(path))
