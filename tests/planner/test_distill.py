"""Planner distillation end to end on a tiny run: the adapter it writes is one that llama.cpp
applies (the trained plan becomes likely), an interrupted run resumes to the same weights, and
the data are the planner's own prompts with optimal targets."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.planner.distill import DistillConfig, build_examples, distill

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.xdist_group("distill")  # one converted-base cache entry

# two steps, one example each; a small learning rate (3e-3 overshoots on the first step and
# needs two more to recover) already halves the trained plans' loss under llama.cpp
# compile examples: the guidance compiler's short prompts make every step of this test a
# fraction of a planning example's (the training loop is the same for both)
TINY = dict(tasks=("sandwich-5", "grocery"), problems=2, seed=0, steps=2, lr=5e-4, warmup=1,
            checkpoint_every=1, guided_share=1.0, changed_share=0.0, compile_share=1.0)


def test_examples_are_the_planner_prompt_with_an_optimal_plan():
    from sgdt.data import domain_path
    from sgdt.planner.backend import render_plain
    from sgdt.planner.prompts import planning_messages
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.solve import solve
    from sgdt.symbolic.validate import validate

    cfg = DistillConfig(tasks=("sandwich-6", "grocery"), problems=4, seed=30, guided_share=1.0,
                        changed_share=1.0)
    examples = build_examples(cfg)
    assert [e.task for e in examples] == ["sandwich-6", "grocery"] * 2
    assert all(e.change >= 1 for e in examples if e.task == "sandwich-6")
    for ex in examples:
        spec = generate("sandwich", items=6, seed=ex.seed, change=ex.change) \
            if ex.task == "sandwich-6" else generate("grocery", seed=ex.seed)
        task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
        system, first = planning_messages(task, ex.guidance)
        assert ex.prompt == render_plain(system, [first])  # exactly what the planner sends
        verdict = validate(task, ex.target)
        assert verdict.valid and verdict.plan_length == solve(task).length
        if ex.guidance:  # "Put the X in S." -> the target does
            item, slot = ex.guidance.removeprefix("Put the ").rstrip(".").split(" in ")
            assert any(l.startswith("PUT") and l.endswith(f" {item} {slot}")
                       for l in ex.target.splitlines())


def test_examples_are_rendered_from_the_prompts_folder_given(tmp_path):
    from sgdt.planner.distill import cached_examples

    plain = build_examples(DistillConfig(tasks=("sandwich-5",), problems=1, seed=5))
    ablated = DistillConfig(tasks=("sandwich-5",), problems=1, seed=5,
                            prompts=str(REPO / "examples" / "prompts-no-digest"))
    [no_digest] = build_examples(ablated)
    assert "Stack order, bottom to top" in plain[0].prompt
    assert "Stack order" not in no_digest.prompt and no_digest.target == plain[0].target
    # the cache of one --out folder knows which templates its examples were rendered from
    cached_examples(DistillConfig(tasks=("sandwich-5",), problems=1, seed=5), tmp_path)
    [again] = cached_examples(ablated, tmp_path)
    assert again.prompt == no_digest.prompt
    with pytest.raises(InputError, match="prompts folder"):
        DistillConfig(prompts=str(tmp_path / "missing")).check()


def test_eight_item_sandwiches_cannot_change_items_and_are_kept_plain():
    # An 8-item recipe uses all eight foods: there is nothing to swap in.
    examples = build_examples(DistillConfig(tasks=("sandwich-8",), problems=2, changed_share=1.0))
    assert [e.change for e in examples] == [0, 0] and all(e.plan_length == 16 for e in examples)


def test_sorting_goal_variants_pose_other_targets_on_training_layouts():
    from sgdt.data import domain_path
    from sgdt.planner.backend import render_plain
    from sgdt.planner.distill.data import training_problems
    from sgdt.planner.parse import parse_llm_plan
    from sgdt.planner.prompts import planning_messages
    from sgdt.planner.spelling import spelling
    from sgdt.symbolic.pddl import parse_task
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.solve import solve
    from sgdt.symbolic.validate import validate_steps
    from sgdt.tasks.sort.symbolic import CUBES, GOAL, layout_split, start_panels

    cfg = DistillConfig(tasks=("sort",), problems=4, seed=40, retarget_share=1.0)
    examples = build_examples(cfg)  # (raises where a target is not Fast Downward's length)
    goals = set()
    for ex in examples:
        assert ex.retarget
        spec = generate("sort", seed=ex.seed)
        assert layout_split(start_panels(spec)) == "train"  # the table is training content
        text, _ = spec.family.goal_variant(spec, np.random.default_rng([ex.seed, 13]))
        task = parse_task(domain_path("cube-sorting").read_text(), text)
        goal = dict(task.goal_facts()["on"])
        goals.add(tuple(goal[c] for c in CUBES))
        system, first = planning_messages(task)
        assert ex.prompt == render_plain(system, [first])  # the other goal is what it reads
        # the target, read as the planner reads the model, is an optimal plan of that goal
        parsed = parse_llm_plan(ex.target, task, spelling(task))
        assert parsed.ok and validate_steps(task, parsed.steps).valid
        assert len(parsed.steps) == solve(task).length
    assert GOAL not in goals and len(goals) > 1
    # only a family with goal variants is retargeted; without the share, none is
    kept, _ = training_problems(DistillConfig(tasks=("sandwich-5", "sort"), problems=6,
                                              retarget_share=1.0))
    assert [p.retarget for p in kept] == [False, True] * 3
    plain, _ = training_problems(DistillConfig(tasks=("sort",), problems=6))
    assert not any(p.retarget for p in plain)
    with pytest.raises(InputError, match="no family of --tasks offers"):
        DistillConfig(tasks=("sandwich-5",), retarget_share=0.5).check()


def test_no_goal_variant_renames_an_evaluation_problem():
    """RoCo's target panels in another order would pose a held-out problem with the cubes
    renamed (or mirrored); every variant of every training table draws other panels, and its
    plan is a shortest one to that goal."""
    from sgdt.tasks.sort.symbolic import (CUBES, GOAL, PANEL_XY, Sort, _to_goal, all_layouts,
                                          layout_split)
    from sgdt.symbolic.tasks import TaskSpec

    family, drawn = Sort(), 0
    for i, start in enumerate(all_layouts("any")):
        if layout_split(start) != "train":
            continue
        spec = TaskSpec("sort", CUBES, {}, {c: PANEL_XY[start[c]] for c in CUBES}, 0, "any")
        state = tuple(start[c] for c in CUBES)
        for k in range(4):
            text, plan = family.goal_variant(spec, np.random.default_rng([i, k, 13]))
            goal = tuple(text.split(f"(on {c} ")[-1].split(")")[0] for c in CUBES)
            assert set(goal) != set(GOAL) and goal != state, (start, goal)
            assert len(plan) == _to_goal(goal)[state] > 0
            drawn += 1
    assert drawn == 4 * 113


def test_config_refuses_held_out_seeds():
    with pytest.raises(InputError, match="below 10000"):
        DistillConfig(seed=9990, problems=20).check()
    with pytest.raises(InputError, match="unknown task"):
        DistillConfig(tasks=("sandwich-7",)).check()
    for name in ("midtask_share", "midtask_held_share"):
        with pytest.raises(InputError, match=f"--{name.replace('_', '-')} must be a fraction"):
            DistillConfig(**{name: 1.5}).check()


def _nll(llm, prompt: str, target: str) -> list[float]:
    """Negative log-likelihood of each token of ``target`` after ``prompt`` under llama.cpp:
    the prompt in one pass, then the target a token at a time, reading only the last
    position's logits (logits over every prompt position would cost the 262k-word output
    layer each time)."""
    import llama_cpp

    p = llm.tokenize(prompt.encode(), add_bos=True, special=True)
    t = llm.tokenize(target.encode(), add_bos=False, special=True)
    llm.reset()
    llm.eval(p)
    out = []
    for token in t:
        logits = np.ctypeslib.as_array(llama_cpp.llama_get_logits(llm.ctx),
                                       shape=(llm.n_vocab(),)).astype(np.float64)
        logits -= logits.max()
        out.append(float(np.log(np.exp(logits).sum()) - logits[token]))
        llm.eval([token])
    return out


@pytest.mark.slow
@pytest.mark.llm
def test_tiny_distillation_adapter_is_applied_by_llama_cpp_and_resumes(tmp_path):
    from llama_cpp import Llama
    from safetensors.torch import load_file

    from sgdt.planner.adapter import read_adapter
    from sgdt.planner.backend import default_threads, embedded_model_path

    full = distill(DistillConfig(**TINY), tmp_path / "full")
    # two steps over two problems: their losses are not comparable one to one; that the
    # adapter learnt is checked below on llama.cpp's likelihood of a trained plan
    assert len(full.losses) == 2 and all(0 < x < 20 for x in full.losses)
    record = json.loads((tmp_path / "full" / "training.json").read_text())
    assert record["base_sha256"] and record["data_sha256"] and len(record["losses"]) == 2
    info = read_adapter(full.adapter)
    assert info.rank == 16 and info.tensors == 18 * 7 * 2

    # `sgdt distill-planner` killed (SIGKILL) once its step-1 checkpoint is written, then
    # resumed: the same losses and weights as the uninterrupted run.
    import signal
    import subprocess
    import sys
    import time

    exe = str(Path(sys.executable).parent / "sgdt")
    cli = [exe, "distill-planner", "--out", str(tmp_path / "cut"), "--tasks",
           ",".join(TINY["tasks"])]
    for key in ("problems", "seed", "steps", "lr", "warmup", "checkpoint_every", "guided_share",
                "changed_share", "compile_share"):
        cli += ["--" + key.replace("_", "-"), str(TINY[key])]
    proc = subprocess.Popen(cli, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    progress_file = tmp_path / "cut" / "checkpoint" / "progress.json"
    while True:
        try:
            if json.loads(progress_file.read_text())["step"] >= 1:
                break
        except (OSError, ValueError, KeyError):
            pass
        assert proc.poll() is None, "distill-planner ended before it was killed"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    assert not (tmp_path / "cut" / "adapter.gguf").exists()  # nothing reads as finished
    assert json.loads(progress_file.read_text())["step"] == 1
    with pytest.raises(InputError, match="--resume"):
        distill(DistillConfig(**TINY), tmp_path / "cut")
    trained = []  # a restart from step 0 would give the same weights too (it is seeded)
    resumed = distill(DistillConfig(**TINY), tmp_path / "cut", resume=True,
                      progress=lambda stage, k, n, _: trained.append(k) if stage == "train"
                      else None)
    assert trained == [2] and resumed.losses == full.losses
    a = load_file(str(tmp_path / "full" / "checkpoint" / "lora.safetensors"))
    b = load_file(str(tmp_path / "cut" / "checkpoint" / "lora.safetensors"))
    assert a.keys() == b.keys() and all(bool((a[k] == b[k]).all()) for k in a)

    # llama.cpp applies the adapter: the trained target is clearly more likely than under the
    # base (after two steps 0.3-0.65 times the base's loss, as the drawn example goes; an
    # adapter not applied: 1.0).
    rows = (tmp_path / "full" / "examples.jsonl").read_text().splitlines()[1:]
    ex = json.loads(rows[0])
    model = str(embedded_model_path())
    threads = default_threads()
    base = Llama(model_path=model, n_ctx=2048, n_threads=threads, verbose=False)
    tuned = Llama(model_path=model, n_ctx=2048, n_threads=threads, verbose=False,
                  lora_path=str(full.adapter))
    # "<eos>" is one special token after the target's own (llama.cpp splits at special tokens)
    t = base.tokenize(ex["target"].encode(), add_bos=False, special=True)
    assert base.tokenize((ex["target"] + "<eos>").encode(), add_bos=False, special=True) == \
        [*t, base.token_eos()]
    per_base = _nll(base, ex["prompt"], ex["target"])
    per_tuned = _nll(tuned, ex["prompt"], ex["target"] + "<eos>")  # the end token is trained too
    assert len(per_tuned) == len(per_base) + 1
    nll_base, nll_tuned = np.mean(per_base), np.mean(per_tuned[:-1])
    assert nll_tuned < 0.75 * nll_base, (nll_base, nll_tuned)
    # and agrees with the trainer's own loss on that example (the export is the trained model)
    from sgdt.planner.distill import (Example, add_lora, encode, frozen_linears_to_bf16,
                                      load_base, plan_loss)

    import torch

    tok, hf = load_base(embedded_model_path(), threads)
    peft_model = add_lora(hf, 16, 32.0)
    with torch.no_grad():
        for name, p in peft_model.named_parameters():
            if name in a:
                p.copy_(a[name])
        ids, n = encode(tok, Example(**ex))
        hf_nll = plan_loss(peft_model, ids, n, bf16=False).item()
    target_only = np.mean(per_tuned)
    assert abs(target_only - hf_nll) < 0.25 * hf_nll + 0.02, (target_only, hf_nll)
    # the trainer's bfloat16 weights give exactly the loss of autocast on float32 weights
    # (an identity of the arithmetic, so the example's last 48 tokens show it as well)
    short, n_short = ids[-48:], min(n, 24)
    with torch.no_grad():
        autocast_nll = plan_loss(peft_model, short, n_short, bf16=True).item()
        frozen_linears_to_bf16(peft_model)
        assert plan_loss(peft_model, short, n_short, bf16=True).item() == autocast_nll

    # --init from the GGUF (the shipped adapter's only form) gives the trained weights back,
    # to float16's precision; an adapter of another base is refused
    from sgdt.errors import ResourceError
    from sgdt.planner.distill.train import _gguf_weights

    back = _gguf_weights(peft_model, full.adapter, record["base_sha256"])
    assert back.keys() == a.keys()
    assert all(torch.allclose(back[k], a[k].float(), rtol=2e-3, atol=1e-5) for k in a)
    with pytest.raises(ResourceError, match="another base"):
        _gguf_weights(peft_model, full.adapter, "0" * 64)


@pytest.mark.slow
@pytest.mark.llm
def test_converted_base_is_cached_checked_and_equal_to_the_gguf():
    """transformers reads the GGUF in about 45 s; sgdt caches the float32 conversion once. The
    cached copy holds the GGUF's own weights (dequantised by the gguf package) and tokenises
    as llama.cpp does; a damaged copy is not used, and a bad entry is replaced whole."""
    import shutil

    import gguf
    from llama_cpp import Llama

    from ggml_gguf import tensor_bytes
    from sgdt.io import sha256_file
    from sgdt.planner.distill import base as d
    from sgdt.planner.backend import default_threads, embedded_model_path, embedded_sha256

    path = embedded_model_path()
    sha = embedded_sha256(path)
    tok0, model0 = d.load_base(path, default_threads())  # converts (and caches) or reads the cache
    folder = d.converted_folder(sha)
    assert (folder / d.CONVERTED_MARK).is_file()
    # copies beside the cache entry (hard links where the file is not changed below)
    copy = folder.with_name(f"test-copy-{os.getpid()}")
    other = folder.with_name(f"test-entry-{os.getpid()}")
    try:
        shutil.copytree(folder, copy, copy_function=os.link)
        tok, model = d._load_converted(copy, sha)
        names = (("self_attn.q_proj", "attn_q"), ("mlp.down_proj", "ffn_down"))
        pairs = [(f"model.layers.{layer}.{ours}", f"blk.{layer}.{theirs}.weight")
                 for layer in (0, 17) for ours, theirs in names]
        raw = tensor_bytes(path, [theirs for _, theirs in pairs])
        for ours, theirs in pairs:
            got = model.get_submodule(ours).weight.detach().numpy()
            data, kind = raw[theirs]  # stored row by row: a row is one output's weights
            want = gguf.quants.dequantize(data.reshape(got.shape[0], -1),
                                          gguf.GGMLQuantizationType(kind))
            assert got.shape == want.shape and np.array_equal(got, want), ours
        vocab = Llama(model_path=str(path), vocab_only=True, verbose=False)
        text = "PICK chad bread_slice1\nPUT chad bread_slice1 cutting_board\n(on-table ham)"
        assert tok(text)["input_ids"] == vocab.tokenize(text.encode(), add_bos=True,
                                                         special=False)
        assert tok.eos_token_id == vocab.token_eos()
        # another base model's sha256, a flipped byte in the weights, a torn record: not used
        assert d._load_converted(copy, "0" * 64) is None
        weights = copy / "model.safetensors"
        weights.unlink()  # the cache's own file keeps its bytes
        shutil.copyfile(folder / "model.safetensors", weights)
        with open(weights, "r+b") as handle:
            handle.seek(weights.stat().st_size // 2)
            byte = handle.read(1)
            handle.seek(-1, os.SEEK_CUR)
            handle.write(bytes([byte[0] ^ 0x01]))
        assert d._load_converted(copy, sha) is None
        (copy / d.CONVERTED_MARK).unlink()
        (copy / d.CONVERTED_MARK).write_text("{not json")
        assert d._load_converted(copy, sha) is None
        # an entry whose files check out but do not load is replaced whole by a new save (of a
        # one-layer model of the same class: the mechanism, without another 1 GB written)
        other.mkdir()
        (other / "config.json").write_text("{}")
        (other / d.CONVERTED_MARK).write_text(json.dumps(
            {"base_sha256": sha, "files": {"config.json": sha256_file(other / "config.json")}}))
        assert d._intact(other, sha) and d._load_converted(other, sha) is None
        c = model0.config.to_dict()
        small = type(model0)(type(model0.config)(**{
            **c, "num_hidden_layers": 1, "layer_types": c["layer_types"][:1], "hidden_size": 32,
            "intermediate_size": 64, "head_dim": 16, "num_attention_heads": 2,
            "num_key_value_heads": 1, "vocab_size": 300}))
        d._save_converted(other, tok0, small, sha)
        loaded = d._load_converted(other, sha)
        assert loaded is not None and loaded[1].config.num_hidden_layers == 1
        got, want = loaded[1].state_dict(), small.state_dict()
        assert got.keys() == want.keys() and all(bool((got[k] == want[k]).all()) for k in want)
        assert loaded[0]("ham")["input_ids"] == tok0("ham")["input_ids"]
        assert not list(folder.parent.glob(f".{other.name}.*"))  # no staging left behind
    finally:
        shutil.rmtree(copy, ignore_errors=True)
        shutil.rmtree(other, ignore_errors=True)


def test_the_examples_cache_is_built_again_when_the_held_out_problems_change(tmp_path,
                                                                           monkeypatch):
    import sgdt.symbolic.splits as splits
    from sgdt.planner.distill import cached_examples

    cfg = DistillConfig(tasks=("sandwich-5",), problems=1, seed=5)
    built = []
    progress = lambda phase, k, n, info: built.append(phase)  # noqa: E731
    cached_examples(cfg, tmp_path, progress)
    cached_examples(cfg, tmp_path, progress)
    assert built == ["data"]  # built once, then read
    problems, layouts = splits.reserved_keys()
    extra = ("sandwich", ("bread_slice1",), (), None)
    monkeypatch.setattr(splits, "reserved_keys", lambda: (problems | {extra}, layouts))
    cached_examples(cfg, tmp_path, progress)
    assert built == ["data", "data"]
