"""Distil Fast Downward's optimal plans into a LoRA adapter for the planner's LLM.

For each training problem (seeds below 10000) we render exactly the prompt the planner sends,
take an optimal plan as the target, and fine-tune a LoRA on the GGUF's own weights (loaded and
dequantised by transformers) with the loss on the plan tokens only. The adapter is written as a
GGUF LoRA that llama.cpp applies at load time (sgdt.planner.adapter).

Targets: Fast Downward solves every problem optimally; the target is the problem's canonical
optimal plan (each item picked, then put, in stack or packing order), checked by the validator
and of Fast Downward's optimal length. FD's own plans interleave the arms by tie-breaking rules
that the problem text does not show; ``--targets fd`` trains on them verbatim instead.

Guidance: a share of grocery problems carries operator guidance that the domain leaves free
("Put the milk in bin_back_left."); its target is optimal under that added goal.

Checkpoints (every ``checkpoint_every`` steps) hold the LoRA weights and the AdamW state as
safetensors and the progress as JSON; ``resume`` continues bit for bit (the data order is a pure
function of the seed). Nothing is pickled.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

from sgdt.data import cache_dir
from sgdt.errors import InputError, ResourceError
from sgdt.io import atomic_write_bytes, atomic_write_text, sha256_file

TRAIN_SEED_LIMIT = 10000
TASK_CHOICES = ("sandwich-5", "sandwich-6", "sandwich-8", "grocery")


@dataclass
class DistillConfig:
    """Settings of ``sgdt distill-planner``; each field's docstring is its help text."""

    tasks: tuple[str, ...] = ("sandwich-5", "sandwich-6", "grocery")
    """Problem families to train on (sandwich-8 is left out for a zero-shot column)."""
    problems: int = 1200
    """Training problems, spread over the tasks in turn."""
    seed: int = 0
    """First problem seed; problem k uses seed + k (all below 10000)."""
    steps: int = 1200
    """Optimiser steps of one problem each (the data repeats once exhausted)."""
    rank: int = 16
    """LoRA rank."""
    alpha: float = 32.0
    """LoRA alpha (the update is scaled by alpha / rank)."""
    lr: float = 3e-4
    """Peak learning rate (AdamW, linear warm-up, cosine decay to 10 %)."""
    warmup: int = 30
    """Warm-up steps."""
    weight_decay: float = 0.0
    """AdamW weight decay on the LoRA weights."""
    changed_share: float = 0.5
    """Share of sandwich problems with 1 to 3 changed items."""
    guided_share: float = 0.3
    """Share of grocery problems with slot guidance."""
    targets: str = "canonical"
    """canonical (an optimal plan in stack/packing order) or fd (Fast Downward's plan)."""
    model: Optional[str] = None
    """Base GGUF; default the embedded Gemma 3 270M."""
    checkpoint_every: int = 100
    """Steps between checkpoints."""
    threads: int = 0
    """Torch threads (0: torch's default, all cores or $OMP_NUM_THREADS)."""
    bf16: bool = True
    """bfloat16 autocast for the matrix products (about 2x faster on CPUs with AVX-512 BF16)."""
    init: Optional[str] = None
    """Start from the LoRA weights of an earlier distill-planner --out folder (fine-tuning)."""

    def check(self) -> None:
        bad = [t for t in self.tasks if t not in TASK_CHOICES]
        if bad:
            raise InputError(f"unknown task {bad[0]!r}; choose from {', '.join(TASK_CHOICES)}")
        if not self.tasks:
            raise InputError("no task to train on")
        if self.problems < 1 or self.steps < 1 or self.rank < 1:
            raise InputError("--problems, --steps and --rank must be positive")
        if self.seed < 0 or self.seed + self.problems > TRAIN_SEED_LIMIT:
            raise InputError(f"training seeds must stay below {TRAIN_SEED_LIMIT} "
                             f"(seed {self.seed} + {self.problems} problems)")
        if self.targets not in ("canonical", "fd"):
            raise InputError("--targets must be canonical or fd")


@dataclass
class Example:
    task: str
    seed: int
    change: int
    guidance: Optional[str]
    prompt: str
    target: str
    plan_length: int


# ----------------------------------------------------------------------------- data


def spec_for(task: str, seed: int, change: int = 0):
    from sgdt.symbolic.problems import generate

    if task == "grocery":
        return generate("grocery", seed=seed)
    return generate("sandwich", items=int(task.split("-")[1]), seed=seed, change=change)


def max_change(spec) -> int:
    from sgdt.symbolic.problems import FOODS

    return min(len(spec.order) - 2, len([f for f in FOODS if f not in spec.order]))


def slot_guidance(spec, rng) -> tuple[str, str, str]:
    """(guidance text, item, slot) for a grocery spec."""
    from sgdt.symbolic.problems import GROCERY_SLOT_ORDER

    item = spec.order[int(rng.integers(len(spec.order)))]
    slot = GROCERY_SLOT_ORDER[int(rng.integers(len(GROCERY_SLOT_ORDER)))]
    return f"Put the {item} in {slot}.", item, slot


def guided_plan(spec, item: str, slot: str) -> list[str]:
    """The canonical grocery plan with ``item`` in ``slot`` and the rest front to back."""
    from sgdt.symbolic.problems import GROCERY_SLOT_ORDER

    free = [s for s in GROCERY_SLOT_ORDER if s != slot]
    lines = []
    for obj in spec.order:
        robot = spec.owners[obj]
        target = slot if obj == item else free.pop(0)
        lines += [f"PICK {robot} {obj}", f"PUT {robot} {obj} {target}"]
    return lines


def with_goal(problem_text: str, fact: str) -> str:
    """The problem with one more goal fact (for the guided optimum)."""
    k = problem_text.rindex("(:goal (and")
    head = k + len("(:goal (and")
    return problem_text[:head] + f"\n    {fact}" + problem_text[head:]


def make_example(task: str, seed: int, change: int, guided: bool, targets: str) -> Example:
    import numpy as np

    from sgdt.data import domain_path
    from sgdt.planner.backend import render_plain
    from sgdt.planner.parse import parse_llm_plan
    from sgdt.planner.prompts import planning_messages
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.problems import canonical_plan
    from sgdt.symbolic.solve import solve
    from sgdt.symbolic.validate import validate_steps

    spec = spec_for(task, seed, change)
    domain_text = domain_path(spec.domain).read_text()
    problem_text = spec.to_pddl()
    tk = parse_task(domain_text, problem_text)
    guidance = None
    judge = tk
    if guided:
        guidance, item, slot = slot_guidance(spec, np.random.default_rng([seed, 7]))
        judge = parse_task(domain_text, with_goal(problem_text, f"(in {item} {slot})"))
    optimum = solve(judge, "fast-downward-opt", 60.0)
    if targets == "fd":
        lines = [s.verb() for s in optimum.plan]
    else:
        lines = guided_plan(spec, item, slot) if guided else canonical_plan(spec)
    parsed = parse_llm_plan("\n".join(lines), judge)
    verdict = validate_steps(judge, parsed.steps)
    if not (parsed.ok and verdict.valid and len(parsed.steps) == optimum.length):
        raise RuntimeError(f"target for {task} seed {seed} is not optimal: {verdict.reason}")
    system, first = planning_messages(tk, guidance)
    return Example(task, seed, change, guidance, render_plain(system, [first]),
                   "\n".join(lines) + "\n", len(lines))


def build_examples(cfg: DistillConfig, progress: Callable[[int, int], None] | None = None
                   ) -> list[Example]:
    """The training set: problem k is task ``tasks[k % len]`` with seed ``seed + k``."""
    import numpy as np

    rng = np.random.default_rng([cfg.seed, 1])
    out = []
    for k in range(cfg.problems):
        task, seed = cfg.tasks[k % len(cfg.tasks)], cfg.seed + k
        change, guided = 0, False
        if task.startswith("sandwich") and rng.random() < cfg.changed_share:
            most = max_change(spec_for(task, seed))  # 0 for 8 items: every food is in the recipe
            change = int(rng.integers(1, most + 1)) if most else 0
        if task == "grocery":
            guided = bool(rng.random() < cfg.guided_share)
        out.append(make_example(task, seed, change, guided, cfg.targets))
        if progress:
            progress(k + 1, cfg.problems)
    return out


def data_hash(examples: list[Example]) -> str:
    h = hashlib.sha256()
    for ex in examples:
        h.update(json.dumps([ex.prompt, ex.target]).encode())
    return h.hexdigest()


def _cached_examples(cfg: DistillConfig, out: Path, progress) -> list[Example]:
    """The examples, built once per data configuration and kept in ``out/examples.jsonl``."""
    keys = ("tasks", "problems", "seed", "changed_share", "guided_share", "targets")
    wanted = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()
              if k in keys}
    path = out / "examples.jsonl"
    try:
        head, *rows = path.read_text().splitlines()
        if json.loads(head) == wanted and len(rows) == cfg.problems:
            return [Example(**json.loads(r)) for r in rows]
    except (OSError, ValueError, TypeError):
        pass
    examples = build_examples(cfg, (lambda k, n: progress("data", k, n, {})) if progress else None)
    atomic_write_text(path, "\n".join([json.dumps(wanted)] +
                                       [json.dumps(asdict(e)) for e in examples]) + "\n")
    return examples


# ----------------------------------------------------------------------------- model


_BASES: dict[str, tuple] = {}


def load_base(model_path: Path, threads: int, base_sha256: str | None = None):
    """(tokenizer, model) from the GGUF itself: transformers dequantises it to float32. Reading
    the GGUF takes about 45 s (its 262k-token vocabulary is parsed in Python), so the result
    is kept in sgdt's cache (``hf/``, float32 safetensors, checked by sha256 when loaded) and
    in the process; LoRA injection changes a model in place, so callers get deep copies."""
    import copy

    import torch

    from sgdt.planner.backend import embedded_sha256

    torch.set_num_threads(threads)
    key = str(Path(model_path).resolve())
    if key not in _BASES:
        sha = (base_sha256 or embedded_sha256(Path(model_path))
               or sha256_file(model_path, remember=True))
        _BASES[key] = _converted(Path(model_path), sha)
    tok, model = _BASES[key]
    return tok, copy.deepcopy(model)


CONVERTED_MARK = "sgdt-converted.json"


def converted_folder(base_sha256: str) -> Path:
    """Where the converted base model with this GGUF sha256 is cached."""
    import transformers

    return cache_dir() / "hf" / f"{base_sha256[:16]}-transformers-{transformers.__version__}"


def _converted(model_path: Path, base_sha256: str):
    """The converted model from the cache, else converted now and cached (a folder staged
    beside the cache entry and renamed into place, so a half-written copy is never used)."""
    folder = converted_folder(base_sha256)
    loaded = _load_converted(folder, base_sha256)
    if loaded is not None:
        return loaded
    tok, model = _convert(model_path)
    try:
        _save_converted(folder, tok, model, base_sha256)
    except Exception:  # noqa: BLE001 - caching is a saving, not a duty: no room, no access, ...
        pass  # ... and this process still has its model
    return tok, model


def _load_converted(folder: Path, base_sha256: str):
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    if not _intact(folder, base_sha256):
        return None  # missing or damaged: converted again and replaced
    try:
        _quiet_transformers()
        tok = AutoTokenizer.from_pretrained(str(folder))
        model = AutoModelForCausalLM.from_pretrained(str(folder), dtype=torch.float32)
    except Exception:  # noqa: BLE001 - any unreadable cache entry is rebuilt from the GGUF
        return None
    return tok, model


def _intact(folder: Path, base_sha256: str) -> bool:
    try:
        mark = json.loads((folder / CONVERTED_MARK).read_text())
        return (mark.get("base_sha256") == base_sha256 and bool(mark["files"])
                and all(sha256_file(folder / name) == digest for name, digest in mark["files"].items()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _save_converted(folder: Path, tok, model, base_sha256: str) -> None:
    """Stage the entry, then rename it into place. An entry already there (one that did not
    load) is first renamed aside, so no reader ever sees a folder half-replaced."""
    import shutil

    from safetensors.torch import save_model

    from sgdt.io import ensure_room, pid_alive, temp_beside

    folder.parent.mkdir(parents=True, exist_ok=True)
    for stale in folder.parent.glob(f".{folder.name}.*.tmp"):  # left by a killed process
        if not pid_alive(stale.name.split(".")[-3]):
            shutil.rmtree(stale, ignore_errors=True)
    weights = sum(t.numel() * t.element_size() for t in model.state_dict().values())
    ensure_room(folder.parent, weights + (64 << 20), "the converted base model")
    staging, aside = temp_beside(folder), temp_beside(folder, ".old")
    try:
        # transformers refuses save_pretrained on a model read from a GGUF (it still carries
        # the GGUF quantizer): the float32 weights and the config without it are what is kept
        staging.mkdir()
        save_model(model, str(staging / "model.safetensors"))
        config = model.config.to_dict()
        config.pop("quantization_config", None)
        (staging / "config.json").write_text(json.dumps(config, indent=1) + "\n")
        tok.save_pretrained(str(staging))
        files = {p.name: sha256_file(p) for p in sorted(staging.iterdir()) if p.is_file()}
        (staging / CONVERTED_MARK).write_text(json.dumps(
            {"base_sha256": base_sha256, "files": files}, indent=1) + "\n")
        try:
            os.rename(staging, folder)
        except OSError:  # an entry is there: move it aside (atomic), then put ours in place
            os.rename(folder, aside)
            os.rename(staging, folder)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(aside, ignore_errors=True)


def _quiet_transformers() -> None:
    import logging

    from transformers.utils import logging as hf_logging

    hf_logging.set_verbosity_error()
    hf_logging.disable_progress_bar()
    logging.getLogger("transformers").setLevel(logging.ERROR)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")


def _convert(model_path: Path):
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer

    _quiet_transformers()
    try:
        tok = AutoTokenizer.from_pretrained(str(model_path.parent), gguf_file=model_path.name)
        model = AutoModelForCausalLM.from_pretrained(str(model_path.parent),
                                                     gguf_file=model_path.name,
                                                     dtype=torch.float32)
    except Exception as exc:
        raise ResourceError(f"transformers could not load the GGUF ({type(exc).__name__}: {exc})",
                            source=str(model_path)) from None
    return tok, model


def add_lora(model, rank: int, alpha: float):
    from peft import LoraConfig, get_peft_model

    from sgdt.planner.adapter import TARGET_MODULES

    cfg = LoraConfig(r=rank, lora_alpha=alpha, lora_dropout=0.0, bias="none",
                     target_modules=TARGET_MODULES, init_lora_weights=True)
    return get_peft_model(model, cfg)


def frozen_linears_to_bf16(peft_model) -> None:
    """Store the frozen weights of the matrix products in bfloat16, as autocast would cast
    them anyway, so each step does not cast 270M floats again; the output layer gets its own
    copy (it shares its weight with the float32 input embedding). The losses are bitwise the
    same as with float32 weights under autocast."""
    import torch

    base = peft_model.base_model.model
    for name, module in base.model.named_modules():
        if isinstance(module, torch.nn.Linear) and not module.weight.requires_grad \
                and "lora_" not in name:
            module.weight.data = module.weight.data.to(torch.bfloat16)
    base._sgdt_head_bf16 = base.lm_head.weight.detach().to(torch.bfloat16)


def lora_state(peft_model) -> dict:
    """{name: tensor} of the trainable LoRA weights (fp32, detached)."""
    return {n: p.detach().clone() for n, p in peft_model.named_parameters() if p.requires_grad}


def lora_pairs(peft_model) -> dict[str, tuple]:
    """{hf module name: (A, B)} as numpy arrays, for the GGUF writer."""
    pairs: dict[str, list] = {}
    for name, p in peft_model.named_parameters():
        if not p.requires_grad:
            continue
        module, _, rest = name.partition(".lora_")
        slot = 0 if rest.startswith("A") else 1
        pairs.setdefault(module, [None, None])[slot] = p.detach().float().cpu().numpy()
    return {m: (a, b) for m, (a, b) in pairs.items()}


def encode(tok, ex: Example) -> tuple[list[int], int]:
    """(token ids, number of target tokens): the prompt as llama.cpp tokenises it (with BOS),
    then the plan and EOS, tokenised on their own as they are generated."""
    prompt = tok(ex.prompt, add_special_tokens=True)["input_ids"]
    target = tok(ex.target, add_special_tokens=False)["input_ids"] + [tok.eos_token_id]
    return prompt + target, len(target)


def plan_loss(peft_model, ids, n_target: int, bf16: bool):
    """Mean cross-entropy over the target tokens; logits only where they are needed (the
    262k-word output layer over the whole prompt would cost as much as the rest)."""
    import torch
    import torch.nn.functional as F

    base = peft_model.base_model.model  # Gemma3ForCausalLM with LoRA layers inside
    x = torch.tensor([ids])
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        hidden = base.model(input_ids=x).last_hidden_state  # (1, T, d)
        # a 2-D slice: given a 3-D one, the matmul copies the (262k, d) weight transposed,
        # almost a second per step
        head = getattr(base, "_sgdt_head_bf16", None) if bf16 else None
        logits = (F.linear(hidden[0, -n_target - 1:-1], head) if head is not None
                  else base.lm_head(hidden[0, -n_target - 1:-1]))  # (n_target, vocab)
    logits = logits.float()
    cap = getattr(base.config, "final_logit_softcapping", None)
    if cap:
        logits = torch.tanh(logits / cap) * cap
    return F.cross_entropy(logits, x[0, -n_target:])


def lr_at(step: int, cfg: DistillConfig) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return cfg.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def order(n: int, steps: int, seed: int) -> list[int]:
    """The example index of every step: a fresh permutation per pass over the data."""
    import numpy as np

    out: list[int] = []
    epoch = 0
    while len(out) < steps:
        out += [int(i) for i in np.random.default_rng([seed, 2, epoch]).permutation(n)]
        epoch += 1
    return out[:steps]


# ----------------------------------------------------------------------------- training


@dataclass
class DistillResult:
    out: Path
    adapter: Path
    steps: int
    losses: list = field(default_factory=list)
    seconds: float = 0.0


def _save_checkpoint(out: Path, peft_model, opt, step: int, losses: list, record: dict) -> None:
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


def _init_from(peft_model, folder: Path) -> None:
    import torch
    from safetensors.torch import load_file

    path = folder / "checkpoint" / "lora.safetensors"
    try:
        weights = load_file(str(path))
    except Exception as exc:
        raise ResourceError(f"cannot start from this LoRA ({type(exc).__name__}: {exc})",
                            source=str(path)) from None
    params = {n: p for n, p in peft_model.named_parameters() if p.requires_grad}
    if set(weights) != set(params) or any(weights[n].shape != p.shape for n, p in params.items()):
        raise ResourceError("the LoRA to start from has other tensors or shapes (rank?)",
                            source=str(path))
    with torch.no_grad():
        for n, p in params.items():
            p.copy_(weights[n])


def _load_checkpoint(out: Path, peft_model, opt, record: dict) -> tuple[int, list]:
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
            command: str = "") -> DistillResult:
    """Build the data, train the LoRA (resuming from ``out/checkpoint`` if asked), write
    ``out/adapter.gguf`` and ``out/training.json``."""
    import torch

    from sgdt.planner.adapter import ADAPTER_FILE, write_lora_gguf
    from sgdt.planner.backend import embedded_sha256, resolve_model

    cfg.check()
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

    examples = _cached_examples(cfg, out, progress)
    digest = data_hash(examples)
    tok, model = load_base(model_path, threads, base_sha)
    # seeded here, not only above: converting the GGUF draws from torch's generator and
    # reading the cached conversion does not, and the LoRA's A matrices are drawn next
    torch.manual_seed(cfg.seed)
    peft_model = add_lora(model, cfg.rank, cfg.alpha)
    if cfg.bf16:
        frozen_linears_to_bf16(peft_model)
    if cfg.init:
        _init_from(peft_model, Path(cfg.init))
    encoded = [encode(tok, ex) for ex in examples]
    params = [p for p in peft_model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay, betas=(0.9, 0.999))
    config = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()
              if k not in ("threads", "checkpoint_every")}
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
        key = ex.task + (f"-c{ex.change}" if ex.change else "") + ("-guided" if ex.guidance else "")
        counts[key] = counts.get(key, 0) + 1
    training = {"command": command, **record, "base_model": str(model_path),
                "adapter_sha256": sha256_file(adapter, remember=True), "steps": cfg.steps,
                "problems": counts, "seeds": [cfg.seed, cfg.seed + cfg.problems - 1],
                "losses": losses, "seconds": round(time.perf_counter() - start, 1),
                "torch": torch.__version__, "threads": threads}
    atomic_write_text(out / "training.json", json.dumps(training, indent=1) + "\n")
    return DistillResult(out, adapter, cfg.steps, losses, time.perf_counter() - start)
