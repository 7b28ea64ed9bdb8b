"""Inference with a trained GCDT (Algorithm 2) and the paper's inference-stage reward rules,
which update the return-to-go as the episode runs."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from sgdt.errors import InputError


@dataclass
class InferenceReward:
    """The paper's rules (its fields are their constants; the return-to-go starts at α·L and
    each step lowers it by the reward the rules give), and the state of the current
    subgoal's steps."""

    alpha: float = 1.0
    """Return-to-go rule α: the return of one subgoal (the token starts at α times the plan's
    subgoals)."""
    beta: float = 0.05
    """Return-to-go rule β: the penalty of a step that moves away from the subgoal."""
    n: int = 4
    """Return-to-go rule n: the minimal steps per subgoal (rewards are paced in blocks of n
    steps)."""

    def __post_init__(self) -> None:
        if not _finite(self.alpha) or self.alpha <= 0:
            raise InputError(f"alpha (--rtg-alpha) must be a number above 0, not {self.alpha!r}")
        if not _finite(self.beta) or self.beta < 0:
            raise InputError(f"beta (--rtg-beta) must be a number of 0 or more, not "
                             f"{self.beta!r}")
        if isinstance(self.n, bool) or not isinstance(self.n, (int, np.integer)) or self.n < 1:
            raise InputError(f"n (--rtg-n) is a whole number of steps, 1 or more, not "
                             f"{self.n!r}")
        self.new_subgoal()

    def constants(self) -> dict:
        """α, β and n, as a report records them."""
        return {"alpha": float(self.alpha), "beta": float(self.beta), "n": int(self.n)}

    def new_subgoal(self) -> None:
        """Forget the steps so far: a subgoal (or an episode) begins."""
        self.seg: list[float] = []  # rewards of the current subgoal's steps
        self.prev_d, self.pending = float("inf"), None  # last distance; a re-paced reward

    def step(self, d: float) -> float:
        tau = len(self.seg) + 1  # 1-based step within the subgoal
        q, pos = divmod(tau - 1, self.n)
        if pos == 0:  # rule (1): the first step of a block of n
            r = self.alpha / self.n if q == 0 else (self.alpha - sum(self.seg)) / self.n
            self.pending = None
        elif self.pending is not None:  # the correction set by rule (2b)
            r, self.pending = self.pending, None
        elif d <= self.prev_d:  # rule (2a)
            r = self.seg[-1]
        else:  # rule (2b): moving away costs β, the rest of the block is re-paced
            r = self.seg[-1] - self.beta
            block = self.seg[q * self.n:] + [r]
            left = (q + 1) * self.n - tau
            if left > 0:
                self.pending = (self.alpha - sum(block)) / left
        self.seg.append(r)
        self.prev_d = d
        return r


def _finite(value) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) \
        and math.isfinite(value)


RTG_MODES = ("rules", "constant", "zero", "inverted")
# The name the rules' mode had, when "paper" also named an observation, a profile and the
# paper's numbers: still read from the command line and from committed reports.
RTG_ALIASES = {"paper": "rules"}


def rtg_mode_of(name: str) -> str:
    """The return-to-go mode ``name`` stands for (``paper`` reads as ``rules``)."""
    return RTG_ALIASES.get(name, name)


def rtg_token(mode: str, left: float, full: float) -> float:
    """The return-to-go token of ``mode`` (see :func:`run_gcdt`) when the rules' return-to-go
    is ``left`` out of ``full`` = α·L."""
    return {"rules": left, "constant": full, "zero": 0.0, "inverted": full - left}[mode]


def check_arms(cfg, task: str, arms: int) -> None:
    """InputError unless the model's config acts for ``arms`` arms, the task's number."""
    if cfg.arms != arms:
        raise InputError(f"the model acts for {cfg.arms} arms and the {task} task has "
                         f"{arms}: use a checkpoint trained on this task")


def run_gcdt(env, model, seed: int | None = None, reward: InferenceReward | None = None,
             record: bool = False, rtg_mode: str = "rules", watch=None,
             observer=None) -> dict:
    """One episode driven by the model; the env's constraint checker vets every action.

    ``rtg_mode`` says what the return-to-go token carries (an ablation): ``rules``, α·L lowered
    by the paper's inference-stage rules; ``constant``, α·L throughout; ``zero``, 0 throughout;
    ``inverted``, the opposite of the rules: α·L minus the rules' token, so it starts at 0 (the
    token asks for no return at all, as an episode that fails at once has) and rises by the
    reward the rules would take off theirs. The rules ask for what the episode has left to
    collect, the inverted token for what it has collected; the two always sum to α·L.
    ``reward``: the rules with their constants (default the paper's, :class:`InferenceReward`).

    ``watch``: the closed loop's monitor (:class:`sgdt.monitor.watch.Watcher`), called after
    reset as ``watch.start(env)`` and after every step as ``watch(env, info, done)``; it
    answers None (carry on), ``"replanned"`` (the env's remaining subgoals were replaced: the
    return-to-go restarts at α times the subgoals left) or ``"stop"`` (the goal cannot be
    reached: the episode ends now).

    ``observer``: who looks on from outside (the operator's console, :mod:`sgdt.console`):
    ``observer.begin(env, watch)`` after reset, ``observer.before_step(env)`` before every
    action (it may block while the operator pauses: no step is taken, so the arms hold still;
    ``"stop"`` ends the episode before the next action), ``observer.after_step(env, info)``
    after it."""
    import torch

    rtg_mode = rtg_mode_of(rtg_mode)
    if rtg_mode not in RTG_MODES:
        raise ValueError(f"rtg_mode must be one of {', '.join(RTG_MODES)}, not {rtg_mode!r}")
    cfg = model.cfg
    robots = getattr(env, "robots", None)  # (a stand-in env in a test may name none)
    if robots is not None:
        check_arms(cfg, env.task, len(robots))
    n = cfg.goal_dim  # 3 numbers per arm: the tools at the head of the state, the action
    reward = reward or InferenceReward()
    reward.new_subgoal()  # a reward given again starts the episode afresh
    start = time.perf_counter()
    env.record = record
    obs, info = env.reset(seed=seed)
    if watch is not None:
        watch.start(env)
    if observer is not None:
        observer.begin(env, watch)
    L = len(env.subgoals)
    full = reward.alpha * L
    left = full  # the rules' return-to-go, whatever the token carries
    K = cfg.context
    R, S, G, A, T = [], [], [], [], []
    frames = [env.annotated_frame()] if record else []
    infer = 0.0
    k_prev = info["subgoal_index"]
    t = 0
    while True:
        if observer is not None and observer.before_step(env) == "stop":
            break
        R.append([rtg_token(rtg_mode, left, full)])
        S.append(obs)
        G.append(info["g"])
        A.append(np.zeros(n, np.float32))
        T.append(min(t, cfg.max_timestep - 1))
        t0 = time.perf_counter()
        with torch.no_grad():
            to = torch.tensor
            pred, _ = model(to(np.array(R[-K:], np.float32))[None],
                            to(np.array(S[-K:], np.float32))[None],
                            to(np.array(G[-K:], np.float32))[None],
                            to(np.array(A[-K:], np.float32))[None],
                            to(np.array(T[-K:], np.int64))[None])
        disp = pred[0, -1].numpy()
        infer += time.perf_counter() - t0
        action = obs[:n] + disp * cfg.action_scale
        A[-1] = disp.astype(np.float32)
        obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
        t += 1
        left -= reward.step(info["d"])
        if info["subgoal_index"] != k_prev or terminated:
            reward.new_subgoal()
            k_prev = info["subgoal_index"]
        if watch is not None:
            verdict = watch(env, info, terminated or truncated)
            if verdict == "stop":
                break
            if verdict == "replanned":  # new subgoals from where the scene is
                obs, info = env.current()
                remaining = len(env.subgoals) - env.k
                full, left = reward.alpha * len(env.subgoals), reward.alpha * remaining
                reward.new_subgoal()
                k_prev = info["subgoal_index"]
                terminated = remaining == 0
                truncated = not terminated and env.t >= env.h * len(env.subgoals)
        if observer is not None:
            observer.after_step(env, info)
        if terminated or truncated:
            break
    report = env.report()
    if watch is not None:
        report["monitor"] = watch.report()
    report.update(seconds=time.perf_counter() - start,
                  inference_ms_per_step=1000 * infer / max(t, 1), spec=env.task_spec.name)
    if record:
        report["frames"] = frames + env.frames
    return report
