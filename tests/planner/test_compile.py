"""The guidance compiler's plumbing with a scripted model (what the model is asked, under
which grammar, and what becomes of its answer), and the compile examples it is trained on:
every target reads back, and no held-out paraphrase is a training sentence."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ScriptedLLM

from sgdt.errors import InputError
from sgdt.planner.compile import (ANSWER, compile_guidance, compile_messages, edit_grammar,
                                  guide)
from sgdt.planner.distill.guidance import TEMPLATES, UNKNOWN_TEMPLATES, guidance_example
from sgdt.symbolic.guidance import KINDS, GuidanceRefused, Vocabulary, parse_edits, violations
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import generate
from sgdt.symbolic.solve import solve

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_guidance import PARAPHRASES, TEST_PARAPHRASES, fill, load_paraphrases  # noqa: E402


def grocery(seed=10003):
    return Problem(generate("grocery", seed=seed))


def test_the_prompt_names_the_problems_objects_and_the_kinds_of_its_task():
    system, user = compile_messages(Vocabulary.of(grocery().spec), "please  put the milk\n in")
    assert "edits of the planning problem" in system
    assert "ITEMS: apple banana milk soda_can bread cereal" in user
    assert "SLOTS: bin_front_left" in user and "GUIDANCE: please put the milk in" in user
    assert "PLACE item slot" in user and "REPLACE" not in user
    _, sandwich = compile_messages(Vocabulary.of(generate("sandwich", seed=1)), "x")
    assert "REPLACE item item" in sandwich and "SLOTS:" not in sandwich
    assert "\nPLACE item" not in sandwich


def test_the_grammar_is_one_llama_cpp_reads_and_names_only_the_problems_objects():
    from llama_cpp import LlamaGrammar

    vocabulary = Vocabulary.of(grocery().spec)
    grammar = edit_grammar(vocabulary)
    LlamaGrammar.from_string(grammar, verbose=False)  # raises on a malformed grammar
    assert '"bin_back_left"' in grammar and '"dave"' not in grammar
    assert '"REPLACE"' not in grammar and '"UNKNOWN"' in grammar


def test_a_compiled_guidance_changes_the_problem_and_records_its_edits():
    llm = ScriptedLLM(["PLACE milk bin_back_left\nFIRST bob\n"])
    compiled = compile_guidance(grocery(), "Bob starts; the milk goes at the back left.",
                                llm=llm)
    assert [e.line() for e in compiled.edits] == ["PLACE milk bin_back_left", "FIRST bob"]
    assert compiled.words() == ["the milk goes into bin_back_left", "Bob goes first"]
    assert llm.prompts[0].endswith(ANSWER) and "GUIDANCE: Bob starts;" in llm.prompts[0]
    assert compiled.optimal_length == 12 and compiled.confirmed is None
    plan = solve(compiled.problem.pddl).plan
    assert violations(plan, compiled.edits) == []
    data = compiled.to_dict()
    assert data["edits"] == ["PLACE milk bin_back_left", "FIRST bob"] and "seconds" in data


@pytest.mark.parametrize("answer, reason", [
    ("UNKNOWN fridge\n", "no edit of this problem says ('fridge')"),
    ("AVOID bin_front_left\n", "leaves 5 slot(s) for 6 items"),
    ("PLACE milk\n", "could not be compiled"),  # a cut-off answer (the grammar stops others)
    ("", "could not be compiled into any edit"),
])
def test_the_models_answer_is_refused_with_the_reason(answer, reason):
    with pytest.raises(GuidanceRefused) as info:
        compile_guidance(grocery(), "some words", llm=ScriptedLLM([answer]))
    assert reason in str(info.value)


def test_confirmation_and_bad_guidance():
    with pytest.raises(GuidanceRefused, match="did not confirm"):
        compile_guidance(grocery(), "Bob starts.", llm=ScriptedLLM(["FIRST bob\n"]),
                         confirm=lambda c: False)
    ok = compile_guidance(grocery(), "Bob starts.", llm=ScriptedLLM(["FIRST bob\n"]),
                          confirm=lambda c: c.words() == ["Bob goes first"])
    assert ok.confirmed is True
    for bad in ("", "   ", "x" * 501):
        with pytest.raises(InputError):
            compile_guidance(grocery(), bad, llm=ScriptedLLM(["FIRST bob\n"]))


def test_edits_given_as_lines_need_no_model_and_join_the_compiled_ones():
    p = grocery()
    assert guide(p) is None
    given = guide(p, edits="PLACE milk bin_back_left")
    assert [e.line() for e in given.edits] == ["PLACE milk bin_back_left"] and given.text == ""
    both = guide(p, "Bob starts.", "PLACE milk bin_back_left", llm=ScriptedLLM(["FIRST bob\n"]))
    assert [e.line() for e in both.edits] == ["FIRST bob", "PLACE milk bin_back_left"]
    with pytest.raises(InputError, match="--edits:1"):
        guide(p, edits="PLACE milk fridge")


def test_compile_examples_read_back_and_cover_every_kind():
    seen = set()
    for seed in range(60):
        for spec in (generate("grocery", seed=seed), generate("sandwich", items=5, seed=seed)):
            text, edits = guidance_example(spec, np.random.default_rng([seed, 11]))
            assert text and edits
            assert parse_edits("\n".join(e.line() for e in edits), Vocabulary.of(spec)) == edits
            seen.update(e.kind for e in edits)
    assert seen == set(KINDS)


def test_no_held_out_paraphrase_is_a_training_sentence():
    """The paraphrases measure phrasings the compiler was not trained on: their templates are
    none of the training ones, and on the same problems no filled paraphrase equals any
    sentence the training templates draw (1,600 draws per family)."""
    paraphrases = load_paraphrases(PARAPHRASES) + load_paraphrases(TEST_PARAPHRASES)
    training_templates = {t.lower() for ts in TEMPLATES.values() for t in ts} | {
        t.lower() for t in UNKNOWN_TEMPLATES}
    assert not {p["text"].lower() for p in paraphrases} & training_templates
    for phrases in (PARAPHRASES, TEST_PARAPHRASES):  # every kind has held-out phrasings
        assert {e.split()[0] for p in load_paraphrases(phrases) for e in p["edits"]} == \
            set(KINDS)
    for family in ("grocery", "sandwich"):
        specs = [generate(family, seed=s) for s in range(20000, 20004)]
        drawn = {guidance_example(spec, np.random.default_rng([k, n]))[0].lower().rstrip(".")
                 for k, spec in enumerate(specs) for n in range(400)}
        for p, entry in enumerate(paraphrases):
            if entry["task"] not in ("any", family):
                continue
            for spec in specs:
                filled = fill(entry, spec, np.random.default_rng([spec.seed, 19, p]))
                if filled:
                    assert filled[0].lower().rstrip(".") not in drawn, filled[0]
