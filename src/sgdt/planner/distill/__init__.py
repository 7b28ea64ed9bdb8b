"""Distil Fast Downward's optimal plans into a LoRA adapter for the planner's LLM.

For each training problem (seeds below 10000, none with the content of an evaluation problem:
sgdt.symbolic.splits) the trainer renders exactly the prompt the planner
sends, takes an optimal plan as the target, and fine-tunes a LoRA on the GGUF's own weights
(loaded and dequantised by transformers) with the loss on the plan tokens only. The adapter is
written as a GGUF LoRA that llama.cpp applies at load time (sgdt.planner.adapter).

``config`` holds the settings, ``data`` the examples and their hash, ``base`` the converted
base model and its cache, ``lora`` the LoRA and its loss, ``train`` the loop, its checkpoints and
``distill``, the entry point of ``sgdt distill-planner``.
"""

from __future__ import annotations

from sgdt.planner.distill.base import CONVERTED_MARK, converted_folder, load_base
from sgdt.planner.distill.config import TASK_CHOICES, TRAIN_SEED_LIMIT, DistillConfig
from sgdt.planner.distill.data import (Example, TrainingProblem, build_examples,
                                       cached_examples, data_hash, guided_plan, make_example,
                                       max_change, slot_guidance, spec_for, training_problems,
                                       with_goal)
from sgdt.planner.distill.lora import (add_lora, encode, frozen_linears_to_bf16, lora_pairs,
                                       lora_state, plan_loss)
from sgdt.planner.distill.train import DistillResult, distill, lr_at, order

__all__ = ["CONVERTED_MARK", "DistillConfig", "DistillResult", "Example", "TASK_CHOICES",
           "TRAIN_SEED_LIMIT", "TrainingProblem", "add_lora", "build_examples", "cached_examples",
           "converted_folder", "data_hash", "distill", "encode", "frozen_linears_to_bf16",
           "guided_plan", "load_base", "lora_pairs", "lora_state", "lr_at", "make_example",
           "max_change", "order", "plan_loss", "slot_guidance", "spec_for", "training_problems",
           "with_goal"]
