"""The real embedded model through llama-cpp-python: a handful of short generations."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import run_sgdt
from ggml_gguf import copy_with_string
from sgdt.data import domain_path
from sgdt.errors import ResourceError
from sgdt.planner.backend import embedded_model_path, load_llm, resolve_model
from sgdt.symbolic.pddl import parse_task
from sgdt.planner.loop import PlannerConfig, plan_with_llm
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.symbolic.solve import optimal_length
from sgdt.symbolic.validate import validate

pytestmark = [pytest.mark.llm, pytest.mark.slow]


def _task(spec):
    return parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


def test_embedded_model_is_assembled_once_and_checked():
    path = embedded_model_path()
    assert path.is_file() and path.read_bytes()[:4] == b"GGUF"
    stamp = path.with_suffix(".sha256-ok")
    assert stamp.is_file()
    mtime = path.stat().st_mtime_ns
    assert embedded_model_path() == path and path.stat().st_mtime_ns == mtime
    llm = load_llm()
    assert load_llm() is llm  # once per process
    assert not llm.is_chat and "Gemma" in llm.name


def test_choice_grammar_constrains_the_real_model():
    """llama-cpp-python only stores a grammar's text; this runs it: the prompt asks for an
    action that is not among the options, and the grammar forces one of them."""
    from sgdt.planner.grammar import choice_grammar

    llm = load_llm(adapter="none")
    prompt = "Repeat exactly: PICK chad cheese\nPICK chad cheese\nPICK chad cheese\n"
    free = llm.complete(prompt, max_tokens=8).text
    options = ["PUT dave ham cutting_board", "PICK dave bacon"]
    forced = llm.complete(prompt, max_tokens=16, grammar=choice_grammar(options)).text
    assert free.strip() not in options
    assert forced.strip() in options


def test_choose_is_the_grammars_greedy_choice_without_its_cost():
    """LLM.choose walks the options' own tokens instead of masking the vocabulary with a
    grammar: the same choice as the choice grammar's greedy decoding, the model's free line
    where that is an option, one of the options where the model would write none of them,
    and an option that begins another told apart by the newline's likelihood."""
    from sgdt.planner.grammar import choice_grammar

    llm = load_llm(adapter="none")
    prompt = ("Robots: chad, dave. Foods: cheese, ham, bacon.\nPICK chad cheese\n"
              "PUT chad cheese board\nPICK dave ham\nPUT dave ham cheese\nPICK chad bacon\n")
    free = llm.complete(prompt, max_tokens=12, stop=["\n"]).text
    sets = [[free, "PICK dave bacon", "PUT chad bacon board"],
            ["PUT dave ham cutting_board", "PICK dave bacon"],
            ["PUT chad bacon ham", "PUT chad bacon ham cheese", "PICK dave cheese"]]
    first = []
    for options in sets:
        chosen = llm.choose(prompt, options)
        # (the grammar could split an option into other tokens; on these prompts it does not)
        grammar = llm.complete(prompt, max_tokens=24, grammar=choice_grammar(options)).text
        assert chosen.text in options and chosen.text == grammar.strip(), options
        assert chosen.completion_tokens >= 2
        first.append(chosen.text)
    assert first[0] == free
    # whatever the cache holds (nothing, or another text), the same choices
    llm.llama.reset()
    assert llm.choose(prompt, sets[1]).text == first[1]
    llm.complete("Something else entirely.\n", max_tokens=4)
    assert [llm.choose(prompt, o).text for o in sets] == first


def test_no_token_of_the_vocabulary_holds_a_newline_beside_other_text():
    """LLM.choose tokenizes each option as it follows a newline; that is its tokenization in
    the prompt only if no token spans a newline and other text."""
    llm = load_llm(adapter="none")
    mixed = [t for t in range(llm.llama.n_vocab())
             if "\n" in (s := llm.llama.detokenize([t]).decode("utf-8", "replace"))
             and s.strip("\n")]
    assert mixed == []


def test_greedy_generation_repeats_and_prefix_cache_is_reused():
    llm = load_llm()
    prompt = llm.render("You plan robot actions.", ["List three fruits."])
    # the same computation repeats exactly: from an empty cache twice, and from the cache once
    # it holds the prompt (llama.cpp's batched and one-token evaluations of the last prompt
    # token may differ in the last bits, which can flip a near tie, so those two are not
    # compared)
    llm.llama.reset()
    a = llm.complete(prompt, max_tokens=12)
    llm.llama.reset()
    b = llm.complete(prompt, max_tokens=12)
    assert a.text == b.text and a.completion_tokens > 0
    again = [llm.complete(prompt, max_tokens=12).text for _ in range(2)]
    assert again[0] == again[1]
    longer = prompt + a.text + "\nAnd three vegetables:"
    evaluated = []
    real_eval = llm.llama.eval
    llm.llama.eval = lambda tokens: (evaluated.append(len(tokens)), real_eval(tokens))[1]
    try:
        llm.complete(longer, max_tokens=4)
    finally:
        llm.llama.eval = real_eval
    # the first evaluation reads only what follows the cached prefix, not the whole prompt
    assert evaluated and evaluated[0] < llm.count_tokens(longer) - llm.count_tokens(prompt) + 2


def test_speculative_drafts_change_nothing_but_the_number_of_model_calls():
    """A draft from Fast Downward's plan is accepted in long runs (far fewer model calls than
    tokens); on this problem a draft from another problem's plan, or none, gives the same text
    token for token: llama-cpp-python checks every drafted token against the greedy choice. (On
    about 1 problem in 20 the batched check flips a near tie: benchmarks/bench_plan_latency.py.)"""
    from sgdt.planner.loop import _warm_shared_prefix
    from sgdt.planner.prompts import planning_messages
    from sgdt.symbolic.solve import solve

    llm = load_llm()
    task = _task(generate("sandwich", items=5, seed=10002))
    other = _task(generate("sandwich", items=5, seed=10007))
    prompt = llm.render(*planning_messages(task)[:1], [planning_messages(task)[1]])
    out, calls = {}, {}
    for name, ref in (("none", None), ("right", solve(task).plan.text()),
                      ("wrong", solve(other).plan.text())):
        _warm_shared_prefix(llm, prompt, task)  # the same batching of the prompt every time
        before = llm.draft.calls
        out[name] = llm.complete(prompt, max_tokens=160, stop=["\n\n"], reference=ref)
        calls[name] = llm.draft.calls - before
    assert out["none"].text == out["right"].text == out["wrong"].text
    assert out["none"].text.count("\n") >= 9  # a whole 10-step plan
    tokens = out["none"].completion_tokens
    assert calls["none"] >= tokens - 1  # one model call per token without a draft
    assert calls["right"] < tokens / 3


def test_state_decoding_gives_executable_drafts_on_grocery():
    task = _task(generate("grocery", seed=1))
    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=1))
    # the model's own plan on the first attempt (the fallback would also be valid, length 12)
    assert result.source == "llm" and result.replans == 0 and result.first_attempt_correct
    assert result.valid and len(result.plan) == 12
    for attempt in result.attempts:
        if attempt.text:
            assert validate(task, attempt.text).failed_step is None  # every step applies


def test_grammar_decoding_walks_the_grammars_lines_as_the_gbnf_grammar_decodes():
    """Greedy grammar decoding, one ``choose`` a line over the grammar's lines, writes only the
    domain's actions, and with the shipped adapter the same plan as llama.cpp decoding under
    the GBNF grammar (the model hidden its ``choose``), its own on the first attempt."""
    from sgdt.planner.backend import WithoutChoose
    from sgdt.planner.parse import parse_llm_plan

    task = _task(generate("sandwich", items=5, seed=3))
    config = PlannerConfig(decoding="grammar", max_replans=0)
    walked = plan_with_llm(task, config)
    text = walked.attempts[0].text
    parsed = parse_llm_plan(text, task)
    assert parsed.steps and not parsed.problems
    assert all(line.split()[0] in ("PICK", "PUT") for line in text.strip().splitlines())
    assert walked.source == "llm" and walked.first_attempt_correct
    from sgdt.planner.adapter import family_adapter

    llm = load_llm(default_adapter=family_adapter(task.problem_text))  # the one it planned with
    masked = plan_with_llm(task, config, llm=WithoutChoose(llm))
    assert masked.attempts[0].text.strip() == text.strip()


def test_choose_ends_where_the_grammar_that_may_end_ends():
    """``choose(end=True)``: the text may end before an option or after one instead of its
    newline, where an end-of-generation token is likelier, as the choice grammar that may end
    decodes: the shipped adapter ends a plan that is written, and goes on with one that is
    not."""
    from sgdt.planner.grammar import choice_grammar
    from sgdt.planner.prompts import planning_messages

    spec = generate("sandwich", items=5, seed=3)
    task = _task(spec)
    llm = load_llm()
    system, first = planning_messages(task, None, None)
    plan = canonical_plan(spec).verbs()
    ended = []
    for written in (len(plan), 2):
        prompt = llm.render(system, [first]) + "".join(line + "\n" for line in plan[:written])
        options = sorted({plan[min(written, len(plan) - 1)], plan[0], plan[1]})
        chosen = llm.choose(prompt, options, end=True)
        grammar = llm.complete(prompt, max_tokens=16, grammar=choice_grammar(options, True))
        assert chosen.text == grammar.text.strip() and chosen.text in options + [""]
        assert chosen.ended == (not grammar.text.endswith("\n"))
        ended.append(chosen.ended)
    assert ended == [True, False]


@pytest.mark.parametrize("content,message", [
    (None, "model file not found"), (b"", "not a GGUF"), (b"GGUF" + b"\0" * 64, "could not load"),
])
def test_missing_or_corrupt_model(tmp_path, content, message):
    path = tmp_path / "m.gguf"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ResourceError, match=message):
        load_llm(path)
    problem = tmp_path / "g.pddl"
    run_sgdt("problem", "grocery", "-o", str(problem))
    proc = run_sgdt("plan", str(domain_path("grocery-packing")), str(problem), "--planner", "llm",
                    "--model", str(path))
    assert proc.returncode == 6 and message in proc.stderr


def test_model_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SGDT_MODEL", str(tmp_path / "none.gguf"))
    with pytest.raises(ResourceError, match="not found"):
        resolve_model(None)
    monkeypatch.setenv("SGDT_MODEL", str(embedded_model_path()))
    assert resolve_model(None) == embedded_model_path()


def test_evaluate_planner_writes_table1(tmp_path):
    proc = run_sgdt("evaluate-planner", "--tasks", "grocery-guided", "--problems", "1",
                    "--decoding", "state", "--max-replans", "0", "--adapter", "none",
                    "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    report = json.loads((tmp_path / "planner-report.json").read_text())
    (row,) = report["rows"]
    (run,) = report["runs"]
    assert (row["task"], row["decoding"], row["adapter"], row["problems"]) == \
        ("grocery-guided", "state", "none", 1)
    assert run["guidance"].startswith("Put the ") and run["adapter"] is None
    # The row is what the run says: the plan validates, and accuracy counts an LLM plan only.
    spec = generate("grocery", seed=report["seed"])
    verdict = validate(_task(spec), "\n".join(run["plan"]))
    assert verdict.valid and len(run["plan"]) == run["optimal_length"] == 12
    # a guided plan is accurate only when it also follows the guidance
    assert row["accuracy"] == (100.0 if run["source"] == "llm" and run["followed"] else 0.0)
    assert row["guidance_followed"] == (100.0 if run["followed"] else 0.0)
    md = (tmp_path / "planner-report.md").read_text()
    assert "base model, state" in md and "grocery-guided" in md


def test_evaluate_planner_rejects_bad_arguments(tmp_path):
    proc = run_sgdt("evaluate-planner", "--tasks", "sandwich-7", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown task" in proc.stderr
    proc = run_sgdt("evaluate-planner", "--decoding", "beam", "--out", str(tmp_path))
    assert proc.returncode == 2 and "unknown decoding" in proc.stderr


GEMMA_CHAT = ("{{ bos_token }}{% for message in messages %}{% set role = 'model' if "
              "message['role'] == 'assistant' else message['role'] %}{% if role == 'system' %}"
              "{% set role = 'user' %}{% endif %}<start_of_turn>{{ role }}\n"
              "{{ message['content'] | trim }}<end_of_turn>\n{% endfor %}"
              "{% if add_generation_prompt %}<start_of_turn>model\n{% endif %}")


def test_a_model_with_a_chat_template_plans_through_it(tmp_path):
    chat = tmp_path / "gemma-chat.gguf"
    copy_with_string(embedded_model_path(), chat, "tokenizer.chat_template", GEMMA_CHAT)
    llm = load_llm(chat, adapter="none")
    assert llm.is_chat and llm.adapter is None
    prompt = llm.render("SYSTEM TEXT", ["first turn", "an answer", "second turn"])
    # the template's markers, the roles in order, and the generation prompt at the end
    assert prompt.count("<start_of_turn>user") == 3 and "<start_of_turn>model\nan answer" in prompt
    assert prompt.rstrip().endswith("<start_of_turn>model") and "SYSTEM TEXT" in prompt
    task = _task(generate("grocery", seed=3))
    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=0, model=str(chat),
                                               adapter="none"), llm=llm)
    assert result.attempts and result.attempts[0].prompt_tokens > 0
    assert validate(task, result.attempts[0].text).failed_step is None


def test_shared_prefix_is_saved_once_and_loaded_by_a_new_context(tmp_path, monkeypatch):
    from sgdt.planner.backend import LLM

    monkeypatch.setenv("SGDT_CACHE", str(tmp_path))
    prefix = "PDDL DOMAIN:\n" + domain_path("sandwich-making").read_text() + "\nPDDL PROBLEM:\n"
    prompt = prefix + "(define (problem p) (:domain sandwich-making))\nPLAN:\n"
    first = LLM(embedded_model_path(), n_ctx=2048)
    n = first.warm_prefix(prefix)
    (saved,) = (tmp_path / "kv").glob("prefix-*.bin")
    assert n > 100 and first.llama.n_tokens == n
    warm = first.complete(prompt, max_tokens=8)
    # A new context (as in a new process) loads the saved state instead of evaluating it...
    second = LLM(embedded_model_path(), n_ctx=2048)
    assert second.llama.n_tokens == 0
    assert second.warm_prefix(prefix) == n and second.llama.n_tokens == n
    assert list(second.llama.input_ids[:n]) == list(first.llama.input_ids[:n])
    # ...and generates exactly what a context that evaluated the prefix itself generates.
    assert second.complete(prompt, max_tokens=8).text == warm.text
    fresh = tmp_path / "fresh"  # no saved state there: the prefix is evaluated, then the rest
    monkeypatch.setenv("SGDT_CACHE", str(fresh))
    second.llama.reset()
    assert second.warm_prefix(prefix) == n and list(fresh.glob("kv/prefix-*.bin"))
    assert second.complete(prompt, max_tokens=8).text == warm.text
    # (Not compared: the whole prompt evaluated in one batch. Batched differently, the logits
    # differ in their last bits, and on an AVX-512 build of llama.cpp (AMD EPYC, 2026-12-24)
    # a near tie among the first 8 tokens went the other way; the planner always evaluates the
    # prefix first, then the problem, with a saved state or without.)
    monkeypatch.setenv("SGDT_CACHE", str(tmp_path))
    # A torn state file is not trusted: it is replaced.
    saved.write_bytes(saved.read_bytes()[:1000])
    third = LLM(embedded_model_path(), n_ctx=2048)
    assert third.warm_prefix(prefix) == n and saved.stat().st_size > 1000
    for llm in (first, second, third):
        llm.llama.close()


@pytest.mark.parametrize("name,seed,cli", [("sandwich-6", 10001, True),
                                           ("sandwich-8", 10003, False)])
def test_shipped_adapter_plans_held_out_problems_by_itself(tmp_path, name, seed, cli):
    """The done-when of the adapter: the LLM's own plan, first try, valid and optimal (once
    through `sgdt plan --json` as a user runs it, the other problem in this process; a grocery
    problem and three more sandwiches: tests/system/test_fixed_seeds.py)."""
    from sgdt.eval.table1 import problem_for

    spec = problem_for(name, seed)
    task = _task(spec)
    if cli:
        problem = tmp_path / "p.pddl"
        problem.write_text(spec.to_pddl())
        proc = run_sgdt("plan", str(domain_path(spec.domain)), str(problem), "--planner", "llm",
                        "--decoding", "free", "--max-replans", "1", "--json")
        assert proc.returncode == 0, proc.stderr
        out = json.loads(proc.stdout)
        assert set(out) >= {"plan", "valid", "optimal_length", "source", "replans", "attempts",
                            "seconds", "model", "decoding", "tokens_per_second"}
        (attempt,) = out["attempts"]
        assert attempt["valid"] and attempt["reason"] == "valid and optimal"
        assert attempt["text"].split() == " ".join(out["plan"]).split()
        assert out["valid"] and out["decoding"] == "free" and out["tokens_per_second"] > 0
    else:
        out = plan_with_llm(task, PlannerConfig(decoding="free")).to_dict()
    assert out["source"] == "llm" and out["replans"] == 0, out["attempts"]
    assert out["adapter"].endswith("planner-lora/adapter.gguf")
    assert validate(task, "\n".join(out["plan"])).valid
    assert len(out["plan"]) == out["optimal_length"] == optimal_length(task)
    if name == "sandwich-8":  # the base model alone cannot do this: its first draft fails
        base = plan_with_llm(task, PlannerConfig(decoding="free", max_replans=0, adapter="none"))
        assert base.source == "fallback" and len(base.attempts) == 1


def test_execution_replans_ask_the_real_model_then_fall_back_without_a_long_wait():
    """The closed loop's LLM replanner on a knocked stack, with the shipped adapter: the LLM
    is asked (its draft judged by the validator), at most one replan follows, and the episode
    goes on with a valid optimal plan from wherever it came."""
    from sgdt.monitor.watch import Watcher, llm_replanner
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    asked = []
    replan = llm_replanner(PlannerConfig())

    def counting(task, feasibility):
        answer = replan(task, feasibility)
        asked.append(answer)
        return answer

    env = CollabEnv(task="sandwich", items=5, disturb="knock")
    try:
        report = run_episode(env, seed=20003, watch=Watcher(counting, seed=1))
    finally:
        env.close()
    assert asked and report["success"]
    answer = asked[0]
    assert 1 <= answer.attempts <= 2 and answer.source in ("llm", "fallback")
    assert len(answer.plan) == answer.optimal_length
    # the shipped mid-task adapter answers execution replans, the first plan's one the rest
    assert Path(answer.adapter).parent.name == "planner-lora-midtask"


def test_the_shipped_compiler_turns_words_into_edits_that_the_plan_obeys(tmp_path):
    """The issue's own sentence, through the CLI with the real compiler and the real planner:
    the edits are printed in words and the plan, the LLM's or the fallback's, puts the milk
    into the back-left slot; impossible guidance exits 1 with its reason, before planning."""
    spec = generate("grocery", seed=10003)
    problem = tmp_path / "grocery.pddl"
    problem.write_text(spec.to_pddl())
    domain = str(domain_path("grocery-packing"))
    # one draft, then the fallback (the guided drafts' own rate is Table 1's to measure)
    proc = run_sgdt("plan", domain, str(problem), "--planner", "llm", "--json",
                    "--max-replans", "0", "--guidance",
                    "please put the milk into the back-left slot of the bin")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["guidance"]["edits"] == ["PLACE milk bin_back_left"]
    assert f"PUT {spec.owners['milk']} milk bin_back_left" in out["plan"]
    assert "the milk goes into bin_back_left" in proc.stderr
    refused = run_sgdt("plan", domain, str(problem), "--planner", "llm", "--guidance",
                       "put the milk in the fridge")
    assert refused.returncode == 1 and refused.stdout == ""
    assert "fridge" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1


def test_table1s_compiled_column_plans_the_problem_the_compiler_changed():
    """grocery-compiled: the guidance sentence becomes the goal fact by the real compiler,
    and the changed problem is planned: even a fallback plan then puts the item in its slot
    (the guidance is in the problem, not only in the prompt)."""
    from sgdt.eval.table1 import guidance_for, plan_problem, problem_for

    seed = 10002
    guidance, line = guidance_for("grocery-compiled", problem_for("grocery-compiled", seed))
    result, run = plan_problem((None, 1, 1, None),
                               ("default", "default", "free", "grocery-compiled", seed))
    _, _, item, slot = line.split()
    assert run["guidance"] == guidance and run["compiled"] == [f"PLACE {item} {slot}"]
    assert line in result.plan.verbs() and result.valid
    assert run["followed"] == (result.source == "llm")
