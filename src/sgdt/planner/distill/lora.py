"""The LoRA on the base model: its set-up, the loss on the plan tokens only, and its weights
for checkpoints and for the GGUF adapter llama.cpp applies (sgdt.planner.adapter)."""

from __future__ import annotations

from sgdt.planner.adapter import TARGET_MODULES
from sgdt.planner.distill.data import Example


def add_lora(model, rank: int, alpha: float):
    """The peft model with a LoRA of this rank and alpha on the attention and MLP projections
    (the ones the GGUF adapter can carry); the LoRA's B matrices start at zero."""
    from peft import LoraConfig, get_peft_model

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


def lora_parameters(peft_model):
    """(peft parameter name, hf module name, slot 0 for A or 1 for B, parameter) of each
    trainable LoRA matrix."""
    for name, p in peft_model.named_parameters():
        if p.requires_grad:
            module, _, rest = name.partition(".lora_")
            yield name, module, 0 if rest.startswith("A") else 1, p


def lora_pairs(peft_model) -> dict[str, tuple]:
    """{hf module name: (A, B)} as numpy arrays, for the GGUF writer."""
    pairs: dict[str, list] = {}
    for _, module, slot, p in lora_parameters(peft_model):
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
