"""Training the GCDT (Algorithm 1): windows of K steps sampled from the offline data, MSE on
the actions, AdamW with warm-up and cosine decay, gradient clipping, fixed seeds, periodic
checkpoints, resume. Checkpoints are safetensors plus JSON, never pickle."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sgdt.errors import InputError, ResourceError
from sgdt.gcdt import dataset
from sgdt.gcdt.dataset import Trajectories
from sgdt.io import atomic_write_bytes, atomic_write_text
from sgdt.sim.encoder import LEGACY_OBS


@dataclass
class TrainConfig:
    steps: int = 3000
    """Optimizer steps in total (a resumed run continues up to this number)."""
    batch_size: int = 64
    """Windows per step."""
    lr: float = 6e-4
    """Peak learning rate."""
    warmup: int = 200
    """Linear warm-up steps."""
    weight_decay: float = 0.05
    """AdamW weight decay."""
    grad_clip: float = 1.0
    """Gradient norm clip."""
    seed: int = 0
    """Seed of the initialisation and the sampling."""
    checkpoint_every: int = 500
    """Steps between checkpoints."""
    threads: int = 0
    """torch threads (0: all cores)."""


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Learning rate of 0-based ``step``: linear warm-up to ``cfg.lr`` over ``cfg.warmup``
    steps, times a cosine from 1 down to 0.1 over the run."""
    warm = min(1.0, (step + 1) / max(1, cfg.warmup))
    cosine = 0.5 * (1 + math.cos(math.pi * min(1.0, step / max(1, cfg.steps))))
    return cfg.lr * warm * (0.1 + 0.9 * cosine)


def _windows(data, K: int, cfg_model, rng, batch: int):
    """``batch`` windows of up to K steps, each ending at a random step of a random episode,
    right-aligned and zero-padded on the left (M marks the real steps): returns-to-go, states,
    subgoals, actions as tool displacements in model units, timesteps, mask."""
    import torch

    eps = rng.integers(len(data.states), size=batch)
    tools = cfg_model.goal_dim  # 3 numbers per arm, at the head of the state
    R = np.zeros((batch, K, 1), np.float32)
    S = np.zeros((batch, K, cfg_model.state_dim), np.float32)
    G = np.zeros((batch, K, tools), np.float32)
    A = np.zeros((batch, K, tools), np.float32)
    T = np.zeros((batch, K), np.int64)
    M = np.zeros((batch, K), np.float32)
    for b, e in enumerate(eps):
        n = len(data.actions[e])
        t = int(rng.integers(n))
        lo = max(0, t - K + 1)
        span = slice(lo, t + 1)
        m = t + 1 - lo
        S[b, -m:] = data.states[e][span]
        G[b, -m:] = data.goals[e][span]
        R[b, -m:, 0] = data.rtg[e][span]
        A[b, -m:] = (data.actions[e][span] - data.states[e][span, :tools]) / cfg_model.action_scale
        T[b, -m:] = np.arange(lo, t + 1)
        M[b, -m:] = 1.0
    to = torch.from_numpy
    return to(R), to(S), to(G), to(A), to(T), to(M)


def save_checkpoint(out: Path, model, optimizer, record: dict) -> None:
    """model.safetensors, optimizer.safetensors, config.json and training.json in ``out``."""
    import torch
    from safetensors.torch import save


    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "model.safetensors",
                       save({k: v.contiguous() for k, v in model.state_dict().items()}))
    if optimizer is not None:
        names = {id(p): n for n, p in model.named_parameters()}
        tensors, steps = {}, {}
        for group in optimizer.param_groups:
            for p in group["params"]:
                state = optimizer.state.get(p, {})
                for key in ("exp_avg", "exp_avg_sq"):
                    if key in state:
                        tensors[f"{names[id(p)]}.{key}"] = state[key].contiguous()
                if "step" in state:
                    steps[names[id(p)]] = float(state["step"])
        tensors["__rng__"] = torch.get_rng_state()
        atomic_write_bytes(out / "optimizer.safetensors", save(tensors))
        record = {**record, "optimizer_steps": steps}
    atomic_write_text(out / "config.json", json.dumps(model.cfg.to_dict(), indent=2) + "\n")
    atomic_write_text(out / "training.json", json.dumps(record, indent=2) + "\n")


def load_model(path: str | Path):
    """A GCDT from a checkpoint folder (config.json + model.safetensors)."""
    from safetensors.torch import load_file

    from sgdt.gcdt.model import GCDT, GCDTConfig

    path = Path(path)
    if not (path / "config.json").is_file():
        raise ResourceError("not a checkpoint folder (no config.json)", source=str(path))
    try:
        fields = json.loads((path / "config.json").read_bytes().decode("utf-8"))
        if not isinstance(fields, dict):
            raise ValueError(f"expected an object of sizes, found {type(fields).__name__}")
        # a checkpoint that names no observation reads the legacy one, not today's default
        cfg = GCDTConfig(**{"obs": LEGACY_OBS, **fields})
        cfg.check()  # before anything is allocated
    except (TypeError, ValueError) as exc:  # JSONDecodeError and UnicodeDecodeError included
        raise ResourceError(f"bad checkpoint config: {exc}",
                            source=str(path / "config.json")) from None
    weights = path / "model.safetensors"
    try:  # the header alone: sizes that disagree with the weights are refused unallocated
        from safetensors import safe_open

        with safe_open(str(weights), framework="pt") as f:
            held = sum(math.prod(f.get_slice(k).get_shape()) for k in f.keys())
    except Exception as exc:
        raise ResourceError(f"cannot read the weights: {exc}", source=str(weights)) from None
    if held != cfg.param_estimate():
        raise ResourceError(f"config.json's sizes make a model of {cfg.param_estimate():,} "
                            f"parameters; model.safetensors holds {held:,}",
                            source=str(path / "config.json"))
    model = GCDT(cfg)
    try:
        state = load_file(str(weights))
        model.load_state_dict(state)
    except Exception as exc:
        raise ResourceError(f"cannot load the weights: {exc}", source=str(weights)) from None
    model.eval()
    return model


def train(data_paths: list[str], out: str | Path, cfg: TrainConfig, model_cfg=None,
          init: str | None = None, resume: bool = False,
          progress: Optional[Callable[[int, float], None]] = None) -> dict:
    import torch
    from safetensors.torch import load_file

    from sgdt.gcdt.model import GCDT, GCDTConfig

    out = Path(out)
    parts = [dataset.load(p) for p in data_paths]  # looked up here, so a test can stand in
    data = Trajectories([s for d in parts for s in d.states], [g for d in parts for g in d.goals],
                        [a for d in parts for a in d.actions], [r for d in parts for r in d.rtg],
                        {"datasets": [d.meta for d in parts]})
    kinds = sorted({d.meta.get("obs", LEGACY_OBS) for d in parts})
    if len(kinds) > 1:
        raise InputError(f"the datasets hold different observations ({', '.join(kinds)}): "
                         "train on one kind at a time")
    obs = kinds[0]
    counts = sorted({int(d.meta.get("arms", 2)) for d in parts})
    if len(counts) > 1:
        raise InputError(f"the datasets come from tasks of {' and '.join(map(str, counts))} "
                         "arms: train on one number of arms at a time")
    arms = counts[0]
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    record = {"train": asdict(cfg), "data": [str(p) for p in data_paths],
              "data_sha256": [d.meta.get("sha256") for d in parts], "init": init,
              "losses": [], "step": 0, "seconds": 0.0}
    if resume and (out / "training.json").is_file():
        model = load_model(out)
        if model.cfg.obs != obs:
            raise InputError(f"the run in {out} reads the {model.cfg.obs!r} observation and "
                             f"the data hold {obs!r}", source=str(out))
        if model.cfg.arms != arms:
            raise InputError(f"the run in {out} acts for {model.cfg.arms} arms and the data "
                             f"hold {arms}", source=str(out))
        model.train()
        record = json.loads((out / "training.json").read_text())
    elif init:
        model = load_model(init)
        model.train()
        if model.cfg.obs != obs:
            raise InputError(f"the --init checkpoint reads the {model.cfg.obs!r} observation "
                             f"and the data hold {obs!r}", source=str(init))
        if model.cfg.arms != arms:
            raise InputError(f"the --init checkpoint acts for {model.cfg.arms} arms and the "
                             f"data hold {arms}", source=str(init))
        if model_cfg is not None and (model_cfg.use_goals, model_cfg.context) != (
                model.cfg.use_goals, model.cfg.context):
            raise InputError(f"the --init checkpoint has use_goals={model.cfg.use_goals} and "
                             f"context {model.cfg.context}; fine-tuning keeps its architecture, "
                             "so drop --no-subgoals / --context or choose another checkpoint",
                             source=str(init))
    else:
        from dataclasses import replace

        model_cfg = replace(model_cfg or GCDTConfig(), obs=obs, arms=arms)
        try:
            model_cfg.check()
        except ValueError as exc:
            raise InputError(f"model sizes: {exc}") from None
        model = GCDT(model_cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay,
                            betas=(0.9, 0.95))
    start_step = record.get("step", 0)
    if resume and (out / "optimizer.safetensors").is_file():
        saved = load_file(str(out / "optimizer.safetensors"))
        steps = record.get("optimizer_steps", {})
        for name, p in model.named_parameters():
            if f"{name}.exp_avg" in saved:
                opt.state[p] = {"step": torch.tensor(steps.get(name, start_step)),
                                "exp_avg": saved[f"{name}.exp_avg"],
                                "exp_avg_sq": saved[f"{name}.exp_avg_sq"]}
        torch.set_rng_state(saved["__rng__"])
    rng = np.random.default_rng(cfg.seed)
    if start_step and "sampler_state" in record:  # the window sampler continues where it was
        rng.bit_generator.state = record["sampler_state"]
    t0 = time.perf_counter() - record.get("seconds", 0.0)
    model.train()
    K = model.cfg.context
    loss_value = math.nan
    for step in range(start_step, cfg.steps):
        lr = lr_at(step, cfg)
        for group in opt.param_groups:
            group["lr"] = lr
        R, S, G, A, T, M = _windows(data, K, model.cfg, rng, cfg.batch_size)
        # a_t is also an input token, but it comes after g_t: the causal mask hides it
        _, loss = model(R, S, G, A, T, targets=A, mask=M)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        loss_value = float(loss.detach())
        if step % 50 == 0 or step == cfg.steps - 1:
            record["losses"].append([step, round(loss_value, 6)])
        if progress:
            progress(step + 1, loss_value)
        if (step + 1) % cfg.checkpoint_every == 0 or step + 1 == cfg.steps:
            record.update(step=step + 1, seconds=time.perf_counter() - t0,
                          samples=(step + 1) * cfg.batch_size,
                          sampler_state=rng.bit_generator.state)
            save_checkpoint(out, model, opt, record)
    record.update(step=cfg.steps, seconds=time.perf_counter() - t0, final_loss=loss_value,
                  sampler_state=rng.bit_generator.state)
    save_checkpoint(out, model, opt, record)
    return record
