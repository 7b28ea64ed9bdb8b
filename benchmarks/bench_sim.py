"""Simulator speed: env steps/s against raw stepSimulation on the same scene, IK checks/s,
and expert episode wall time per task.

    .venv/bin/python benchmarks/bench_sim.py [--episodes 5]

Baseline for the env: the physics alone, i.e. the time of the very p.stepSimulation calls
that each env.step makes (Scene.substeps of them), measured inside the same episodes.
Goals: env overhead <= 1.5 x, IK >= 1,000/s.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import describe  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    args = parser.parse_args()

    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import Expert
    from sgdt.sim.robots import ik_for
    from sgdt.sim.layout import ARMS

    print(f"machine: {describe()}")
    print(f"{'task':<11} {'env step ms':>11} {'physics ms':>11} {'ratio':>6} {'episode s':>10}"
          f" {'steps':>6}")
    for task, items in (("sandwich", 5), ("sandwich", 6), ("sandwich", 8), ("grocery", 6)):
        env = CollabEnv(task=task, items=items)
        step_total, physics_total, n_steps, episode_times, lengths = 0.0, 0.0, 0, [], []
        for seed in range(args.episodes):
            t_ep = time.perf_counter()
            env.reset(seed=seed)
            client = env.scene.client
            raw = client.stepSimulation
            spent = [0.0]

            def timed_step(raw=raw, spent=spent):
                t0 = time.perf_counter()
                raw()
                spent[0] += time.perf_counter() - t0

            client.stepSimulation = timed_step  # the same physics calls, timed
            expert = Expert(env)
            done = False
            while not done:
                action = expert.act()
                spent[0] = 0.0
                t = time.perf_counter()
                _, _, terminated, truncated, _ = env.step(action)
                step_total += time.perf_counter() - t
                physics_total += spent[0]
                n_steps += 1
                done = terminated or truncated
            episode_times.append(time.perf_counter() - t_ep)
            lengths.append(env.t)
        step, physics = step_total / n_steps, physics_total / n_steps
        print(f"{task + '-' + str(items):<11} {1000 * step:>11.2f} {1000 * physics:>11.2f} "
              f"{step / physics:>6.2f} {statistics.fmean(episode_times):>10.2f} "
              f"{statistics.fmean(lengths):>6.1f}")
        env.close()

    rng = np.random.default_rng(0)
    for arm in (ARMS["sandwich"][0], ARMS["grocery"][1]):
        ik = ik_for(arm)
        points = [np.array([rng.uniform(-0.6, 0.6), rng.uniform(0.3, 0.7), rng.uniform(0.17, 0.45)])
                  for _ in range(500)]
        t = time.perf_counter()
        ok = sum(ik.solve(p, None, restarts=0)[1] for p in points)
        dt = time.perf_counter() - t
        print(f"IK checks ({arm.kind}, from home, no restarts): {len(points) / dt:,.0f} / s "
              f"({ok}/{len(points)} solved; goal >= 1,000 / s)")


if __name__ == "__main__":
    main()
