"""The guidance compiler's plumbing with a scripted model (what the model is asked, under
which grammar, and what becomes of its answer), and the compile examples it is trained on:
every target reads back, and no held-out paraphrase is a training sentence."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ScriptedLLM

from sgdt.errors import InputError
from sgdt.planner.compile import (ANSWER, compile_guidance, compile_messages, edit_grammar,
                                  guide)
from sgdt.planner.distill.guidance import guidance_example, phrasings
from sgdt.symbolic.guidance import KINDS, GuidanceRefused, Vocabulary, parse_edits, violations
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import generate
from sgdt.symbolic.solve import solve

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_guidance import HELD_OUT, fill, load_paraphrases  # noqa: E402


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
        compile_guidance(grocery(), "keep the front left slot empty", llm=ScriptedLLM([answer]))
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
    """The paraphrases measure phrasings the compiler was not trained on: the compile
    examples of a training set excluding the held-out files (as the compiler's retrain script
    trains) never read as a held-out paraphrase, in any clause, nor equal a filled one; the
    same set without the exclusion does (so the grammar is wide enough to say some). Failures
    give counts only: the test sentences are not to be read while the compiler is chosen."""
    from sgdt.planner.distill import DistillConfig
    from sgdt.planner.distill.data import training_problems
    from sgdt.planner.distill.guidance import _reads_held_out, held_out_patterns, normalized

    paths = tuple(str(p) for p in HELD_OUT)
    patterns = held_out_patterns(paths)
    assert len(patterns) == sum(len(load_paraphrases(p)) for p in HELD_OUT)
    for phrases in HELD_OUT:  # every kind has held-out phrasings in every set
        kinds = {e.split()[0] for p in load_paraphrases(phrases) for e in p["edits"]}
        assert kinds == set(KINDS), phrases.name

    def sentences(exclude):
        cfg = DistillConfig(tasks=("sandwich-5", "grocery"), problems=800, seed=5000,
                            compile_share=1.0, exclude_guidance=exclude)
        kept, _ = training_problems(cfg)
        return [(p, p.sentence(p.spec())[0]) for p in kept]

    def reading(said):  # how many read as a held-out sentence, in a clause of their own
        return sum(_reads_held_out(t, patterns) for _, t in said)

    assert reading(sentences(())) > 0  # the grammar says some held-out sentences ...
    said = sentences(paths)
    assert reading(said) == 0, "training sentences read as held-out ones"  # ... never here
    drawn = {normalized(t) for _, t in said}
    paraphrases = [p for path in HELD_OUT for p in load_paraphrases(path)]
    equal = 0
    for problem, _ in said[:300]:
        spec = problem.spec()
        for k, entry in enumerate(paraphrases):
            if entry["task"] in ("any", spec.task):
                filled = fill(entry, spec, np.random.default_rng([spec.seed, 19, k]))
                equal += bool(filled) and normalized(filled[0]) in drawn
    assert equal == 0, f"{equal} filled paraphrases are training sentences"


def test_every_frame_expands_to_plain_words():
    from sgdt.planner.distill.guidance import phrasings

    said = phrasings()
    assert len(said) > 3000 and not [p for p in said if set(p) & set("[]|")]


def test_the_exclusion_redraws_an_instruction_that_reads_as_a_held_out_one(tmp_path):
    """Without the exclusion the frames say "Alice starts." and "skip the milk"; with a
    held-out file holding those two phrasings, never, in no part of a sentence, while the
    frames still draw other phrasings of the same edits."""
    from sgdt.planner.distill.guidance import held_out_patterns, normalized

    assert {"{r} starts.", "skip the {i}."} <= phrasings()
    held = tmp_path / "held.toml"
    held.write_text('[[paraphrase]]\ntask = "any"\ntext = "{r} starts"\nedits = ["FIRST {r}"]\n'
                    '[[paraphrase]]\ntask = "any"\ntext = "Skip the {i}!"\nedits = ["OMIT {i}"]\n')
    exclude = held_out_patterns((str(held),))
    spec = generate("grocery", seed=20001)

    def held_parts(text: str) -> int:  # the instructions of a sentence that read as held out
        count = 0
        for part in re.split(r"[;,.!?:]| and | then | also | plus | & ", normalized(text)):
            part = re.sub(r"^(please|could you|can you|ok|ok so|now|um|hey|i'd like this|"
                          r"for this one|this time|note|quick change|one thing) ", "",
                          part.strip())
            count += any(p.match(part) for p in exclude)
        return count

    plain = [guidance_example(spec, np.random.default_rng([7, n])) for n in range(3000)]
    kept = [guidance_example(spec, np.random.default_rng([7, n]), exclude) for n in range(3000)]
    assert sum(held_parts(text) for text, _ in plain) >= 5
    assert sum(held_parts(text) for text, _ in kept) == 0
    firsts = [sum(e.kind == kind for _, edits in kept for e in edits) for kind in ("FIRST", "OMIT")]
    assert min(firsts) > 300
    with pytest.raises(InputError, match="not a paraphrase file"):
        held_out_patterns((str(tmp_path / "none.toml"),))


def test_edits_that_name_what_the_words_do_not_are_refused_as_guesses():
    """"put it at the back" names neither item nor slot: whatever the model writes for it is a
    guess, refused with the role it must name; the same edit from words that name both (in
    any spoken form the training sentences use) is accepted."""
    from sgdt.planner.compile import unnamed

    p = grocery()
    with pytest.raises(GuidanceRefused, match="does not say which item.*'PLACE milk"):
        compile_guidance(p, "put it at the back", llm=ScriptedLLM(["PLACE milk bin_back_left\n"]))
    with pytest.raises(GuidanceRefused, match="does not say which robot"):
        compile_guidance(p, "the other arm starts", llm=ScriptedLLM(["FIRST bob\n"]))
    with pytest.raises(GuidanceRefused, match="does not say which slot"):
        compile_guidance(p, "the milk goes at the back",
                         llm=ScriptedLLM(["PLACE milk bin_back_left\n"]))
    ok = compile_guidance(p, "teh milk -> back-left corner",
                          llm=ScriptedLLM(["PLACE milk bin_back_left\n"]))
    assert [e.line() for e in ok.edits] == ["PLACE milk bin_back_left"]
    for seed in range(300):  # every sentence the training examples draw names its arguments
        for spec in (generate("grocery", seed=seed), generate("sandwich", items=6, seed=seed)):
            text, edits = guidance_example(spec, np.random.default_rng([seed, 5]))
            named = [e for e in edits if e.kind != "UNKNOWN"]
            assert unnamed(named, text, Vocabulary.of(spec)) == [], text


def test_the_shipped_compiler_was_trained_without_any_held_out_sentence():
    """checkpoints/guidance-lora's training excluded every held-out paraphrase file as it is
    now (a held-out file edited or added since means retraining, or its figures would not be
    held out)."""
    import hashlib
    import json

    record = json.loads((ROOT / "checkpoints/guidance-lora/training.json").read_text())
    config = record["config"]
    excluded = dict(zip((Path(p).name for p in config["exclude_guidance"]),
                        config["exclude_guidance_sha256"]))
    for path in HELD_OUT:
        assert excluded.get(path.name) == hashlib.sha256(path.read_bytes()).hexdigest(), \
            path.name
