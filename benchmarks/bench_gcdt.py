"""GCDT speed: inference time per step with the constraint checker, and training samples/s.

    .venv/bin/python benchmarks/bench_gcdt.py [--checkpoint checkpoints/default]

Goal: <= 5 ms per step for the model plus the constraint checker (the simulator's
own step is measured separately by bench_sim.py).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None)
    args = parser.parse_args()

    import torch

    from sgdt.sim.constraints import ConstraintChecker, load_rules
    from sgdt.gcdt.dataset import collect
    from sgdt.pipeline import default_checkpoint
    from sgdt.gcdt.train import TrainConfig, load_model, train

    model = load_model(args.checkpoint or default_checkpoint())
    K = model.cfg.context
    rules = load_rules("sandwich", robots=("chad", "dave"))
    checker = ConstraintChecker(rules, ("chad", "dave"))
    rng = np.random.default_rng(0)
    R, S = torch.rand(1, K, 1), torch.rand(1, K, 13)
    G, A, T = torch.rand(1, K, 6), torch.zeros(1, K, 6), torch.arange(K)[None]
    times = []
    for _ in range(300):
        t = time.perf_counter()
        with torch.no_grad():
            pred, _ = model(R, S, G, A, T)
        action = S[0, -1, :6].numpy() + pred[0, -1].numpy() * model.cfg.action_scale
        checker.check(action, rng.uniform(0.2, 0.5, (2, 3)), 0)
        times.append(time.perf_counter() - t)
    print(f"GCDT inference + constraint checker: median {1000 * statistics.median(times):.2f} ms"
          f" / step, p95 {1000 * np.percentile(times, 95):.2f} ms (goal <= 5 ms; "
          f"{model.num_params():,} parameters, context {K})")

    with tempfile.TemporaryDirectory() as tmp:
        collect("sandwich", 5, 4, 0, 0.0, f"{tmp}/d", workers=1)
        cfg = TrainConfig(steps=200, batch_size=64, warmup=20, checkpoint_every=10**9)
        t = time.perf_counter()
        train([f"{tmp}/d"], f"{tmp}/ck", cfg, model.cfg)
        dt = time.perf_counter() - t
        print(f"training: {cfg.steps * cfg.batch_size / dt:,.0f} samples / s "
              f"({cfg.steps / dt:.1f} steps / s of {cfg.batch_size} windows of {K} steps, "
              f"{torch.get_num_threads()} threads)")


if __name__ == "__main__":
    main()
