"""The training loop of ``sgdt distill-planner``: one problem per AdamW step, a warm-up and a
cosine schedule, checkpoints, and the adapter and training record at the end.

Checkpoints (every ``checkpoint_every`` steps) hold the LoRA weights and the AdamW state as
safetensors and the progress as JSON; ``resume`` continues bit for bit (the data order is a pure
function of the seed). Nothing is pickled.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from sgdt.errors import InputError, ResourceError
from sgdt.io import atomic_write_bytes, atomic_write_text, sha256_file
from sgdt.planner.adapter import ADAPTER_FILE, write_lora_gguf
from sgdt.planner.backend import embedded_sha256, resolve_model
from sgdt.planner.distill.base import load_base
from sgdt.planner.distill.config import DistillConfig, cpu_has_bf16
from sgdt.planner.distill.data import cached_examples, data_hash, training_problems
from sgdt.planner.distill.lora import (add_lora, encode, frozen_linears_to_bf16, lora_pairs,
                                       lora_parameters, lora_state, plan_loss)


def lr_at(step: int, cfg: DistillConfig) -> float:
    """The learning rate of ``step``: linear warm-up to ``cfg.lr``, then cosine decay to 10 %."""
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def order(n: int, steps: int, seed: int) -> list[int]:
    """The example index of every step: a fresh permutation per pass over the data."""
    out: list[int] = []
    epoch = 0
    while len(out) < steps:
        out += [int(i) for i in np.random.default_rng([seed, 2, epoch]).permutation(n)]
        epoch += 1
    return out[:steps]


@dataclass
class DistillResult:
    """Where a run wrote its adapter, and its per-step losses and wall time."""

    out: Path
    adapter: Path
    steps: int
    losses: list = field(default_factory=list)
    seconds: float = 0.0


def _save_checkpoint(out: Path, peft_model, opt, step: int, losses: list, record: dict) -> None:
    """``out/checkpoint/``: the LoRA, AdamW's moments and step counts, then the progress."""
    import torch
    from safetensors.torch import save

    ck = out / "checkpoint"
    atomic_write_bytes(ck / "lora.safetensors", save(lora_state(peft_model)))
    names = {id(p): n for n, p in peft_model.named_parameters() if p.requires_grad}
    tensors, counts = {}, {}
    for group in opt.param_groups:
        for p in group["params"]:
            st = opt.state.get(p)
            if not st:
                continue
            n = names[id(p)]
            tensors[f"{n}.exp_avg"] = st["exp_avg"].contiguous()
            tensors[f"{n}.exp_avg_sq"] = st["exp_avg_sq"].contiguous()
            counts[n] = float(st["step"]) if torch.is_tensor(st["step"]) else st["step"]
    atomic_write_bytes(ck / "optimizer.safetensors", save(tensors))
    state = {"step": step, "losses": losses, "adam_steps": counts, "record": record}
    # Written last: a checkpoint is complete only once progress.json names its step.
    atomic_write_text(ck / "progress.json", json.dumps(state) + "\n")


def _init_from(peft_model, folder: Path, base_sha: str) -> None:
    """Copy the LoRA weights of an earlier run in: its ``checkpoint/lora.safetensors``, or else
    an adapter GGUF (the folder's ``adapter.gguf`` or the file itself, such as the shipped
    ``checkpoints/planner-lora``, float16). ResourceError if they differ in names, shapes or
    base model."""
    import torch

    ck = folder / "checkpoint" / "lora.safetensors"
    if ck.is_file() or not (folder.suffix == ".gguf" or (folder / ADAPTER_FILE).is_file()):
        weights, source = _safetensors_weights(ck), ck
    else:
        source = folder if folder.suffix == ".gguf" else folder / ADAPTER_FILE
        weights = _gguf_weights(peft_model, source, base_sha)
    params = {n: p for n, p in peft_model.named_parameters() if p.requires_grad}
    if set(weights) != set(params) or any(weights[n].shape != p.shape for n, p in params.items()):
        raise ResourceError("the LoRA to start from has other tensors or shapes (rank?)",
                            source=str(source))
    with torch.no_grad():
        for n, p in params.items():
            p.copy_(weights[n])


def _safetensors_weights(path: Path) -> dict:
    from safetensors.torch import load_file

    try:
        return load_file(str(path))
    except Exception as exc:
        raise ResourceError(f"cannot start from this LoRA ({type(exc).__name__}: {exc})",
                            source=str(path)) from None


def _gguf_weights(peft_model, path: Path, base_sha: str) -> dict:
    """{peft parameter name: tensor} read from an sgdt adapter GGUF (see
    :mod:`sgdt.planner.adapter` for its layout)."""
    import gguf
    import torch

    from sgdt.planner.adapter import gguf_name, read_adapter

    info = read_adapter(path)  # ResourceError with the reason if it is not one
    if info.base_sha256 != base_sha:
        raise ResourceError("the adapter to start from was trained on another base model",
                            source=str(path))
    tensors = {t.name: t for t in gguf.GGUFReader(str(path)).tensors}
    out = {}
    for name, module, slot, _ in lora_parameters(peft_model):
        key = f"{gguf_name(module)}.lora_{'ab'[slot]}"
        t = tensors.get(key)
        if t is None:
            raise ResourceError(f"the adapter to start from has no tensor {key}",
                                source=str(path))
        data = np.asarray(t.data, dtype=np.float32)
        out[name] = torch.from_numpy(data.reshape(tuple(int(x) for x in reversed(t.shape))))
    return out


def _load_checkpoint(out: Path, peft_model, opt, record: dict) -> tuple[int, list]:
    """(step, losses) of ``out/checkpoint`` with its weights and AdamW state put back, or
    (0, []) if there is none; ResourceError if it was made from other data, base or settings."""
    import torch
    from safetensors.torch import load_file

    ck = out / "checkpoint"
    try:
        state = json.loads((ck / "progress.json").read_text())
        lora = load_file(str(ck / "lora.safetensors"))
        moments = load_file(str(ck / "optimizer.safetensors"))
    except FileNotFoundError:
        return 0, []
    except Exception as exc:
        raise ResourceError(f"unreadable checkpoint ({type(exc).__name__}: {exc})",
                            source=str(ck)) from None
    for key in ("data_sha256", "base_sha256", "config"):
        if state["record"].get(key) != record.get(key):
            raise ResourceError(f"the checkpoint was made with a different {key}; start a new "
                                f"--out or drop --resume", source=str(ck))
    params = {n: p for n, p in peft_model.named_parameters() if p.requires_grad}
    if set(lora) != set(params):
        raise ResourceError("the checkpoint's LoRA tensors do not match the model", source=str(ck))
    with torch.no_grad():
        for n, p in params.items():
            p.copy_(lora[n])
    for n, p in params.items():
        if n in state["adam_steps"]:
            opt.state[p] = {"step": torch.tensor(state["adam_steps"][n]),
                            "exp_avg": moments[f"{n}.exp_avg"].clone(),
                            "exp_avg_sq": moments[f"{n}.exp_avg_sq"].clone()}
    return int(state["step"]), list(state["losses"])


def distill(cfg: DistillConfig, out: Path, *, resume: bool = False,
            progress: Callable[[str, int, int, dict], None] | None = None,
            command: str = "", midtask=None) -> DistillResult:
    """Build the data, train the LoRA (resuming from ``out/checkpoint`` if asked), write
    ``out/adapter.gguf`` and ``out/training.json``. ``midtask``: where mid-task problems'
    perceived states come from (see :data:`sgdt.planner.distill.data.MidtaskSource`)."""
    import torch

    cfg.check()
    if cfg.bf16 is None:  # the record names what ran, so a resume on another CPU matches it
        cfg = replace(cfg, bf16=cpu_has_bf16())
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError("--out must be a folder", source=str(out))
    if not resume and (out / "checkpoint" / "progress.json").exists():
        raise InputError("this folder holds a checkpoint: pass --resume to continue it, or "
                         "choose a new --out", source=str(out))
    start = time.perf_counter()
    model_path = resolve_model(cfg.model)
    base_sha = embedded_sha256(model_path) or sha256_file(model_path, remember=True)
    threads = cfg.threads or torch.get_num_threads()  # torch's own default honours OMP_NUM_THREADS
    torch.manual_seed(cfg.seed)

    examples = cached_examples(cfg, out, progress, midtask)
    digest = data_hash(examples)
    tok, model = load_base(model_path, threads, base_sha)
    # seeded here, not only above: converting the GGUF draws from torch's generator and
    # reading the cached conversion does not, and the LoRA's A matrices are drawn next
    torch.manual_seed(cfg.seed)
    peft_model = add_lora(model, cfg.rank, cfg.alpha)
    if cfg.bf16:
        frozen_linears_to_bf16(peft_model)
    if cfg.init:
        _init_from(peft_model, Path(cfg.init), base_sha)
    encoded = [encode(tok, ex) for ex in examples]
    params = [p for p in peft_model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.999))
    config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()
              if k not in ("threads", "checkpoint_every")
              and not (k in ("compile_share", "retarget_share", "exclude_guidance")
                       and not v)}  # (a record
    # from before either option matches)
    if cfg.exclude_guidance:  # what the compile sentences never say, as the files then were
        config["exclude_guidance_sha256"] = [sha256_file(p) for p in cfg.exclude_guidance]
    record = {"data_sha256": digest, "base_sha256": base_sha, "config": config}
    step, losses = (_load_checkpoint(out, peft_model, opt, record) if resume else (0, []))
    schedule = order(len(encoded), cfg.steps, cfg.seed)
    peft_model.train()
    while step < cfg.steps:
        ids, n_target = encoded[schedule[step]]
        for group in opt.param_groups:
            group["lr"] = lr_at(step, cfg)
        loss = plan_loss(peft_model, ids, n_target, cfg.bf16)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        step += 1
        losses.append(round(loss.item(), 5))
        if progress:
            progress("train", step, cfg.steps, {"loss": sum(losses[-20:]) / len(losses[-20:])})
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            _save_checkpoint(out, peft_model, opt, step, losses, record)
    adapter = out / ADAPTER_FILE
    write_lora_gguf(adapter, lora_pairs(peft_model), cfg.alpha, base_sha,
                    name=f"sgdt planner LoRA r{cfg.rank}")
    counts: dict[str, int] = {}
    for ex in examples:
        key = ex.task + (f"-c{ex.change}" if ex.change else "") \
            + ("-guided" if ex.guidance else "") + ("-retarget" if ex.retarget else "")
        counts[key] = counts.get(key, 0) + 1
    training = {"command": command, **record, "base_model": str(model_path),
                "adapter_sha256": sha256_file(adapter, remember=True), "steps": cfg.steps,
                "problems": counts,
                "seeds": [min(ex.seed for ex in examples), max(ex.seed for ex in examples)],
                "held_out_skipped": [p.seed for p in training_problems(cfg)[1]],
                "losses": losses, "seconds": round(time.perf_counter() - start, 1),
                "torch": torch.__version__, "threads": threads}
    atomic_write_text(out / "training.json", json.dumps(training, indent=1) + "\n")
    return DistillResult(out, adapter, cfg.steps, losses, time.perf_counter() - start)
