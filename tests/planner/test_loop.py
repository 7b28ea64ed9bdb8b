"""The replan loop, driven by a scripted stand-in for the LLM (unit tests of the loop only;
tests/system/test_llm_real.py runs the real model)."""

from __future__ import annotations

import re

import pytest

from sgdt.data import domain_path
from sgdt.errors import InputError, UnsolvableError
from conftest import ScriptedLLM
from sgdt.planner.backend import Completion
from sgdt.symbolic.pddl import parse_task
from sgdt.planner.loop import PlanResult, PlannerConfig, plan_with_llm
from sgdt.symbolic.plan import parse_plan
from sgdt.symbolic.problems import canonical_plan, generate
from sgdt.symbolic.solve import optimal_length


@pytest.fixture(scope="module")
def spec():
    return generate("sandwich", items=5, seed=2)


@pytest.fixture(scope="module")
def task(spec):
    return parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())


def test_replans_until_valid_and_optimal(task, spec):
    good = canonical_plan(spec).verbs()
    longer = good[:2] + [f"PICK {spec.owners[spec.order[2]]} {spec.order[2]}"] + good[2:]
    llm = ScriptedLLM(["", "gibberish !!", "\n".join(good[2:]), "\n".join(longer),
                       "\n".join(good)])
    result = plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm)
    assert result.source == "llm" and result.valid and result.replans == 4
    assert result.plan.verbs() == good and len(result.attempts) == 5
    reasons = [a.reason for a in result.attempts]
    assert "no action" in reasons[0] and "no action" in reasons[1]
    assert "not applicable" in reasons[2]
    # the longer plan may be invalid (double pick) or non-optimal: either way it is refused
    assert not result.attempts[3].valid
    assert reasons[4] == "valid and optimal"
    # every replan prompt carries the previous draft and the validator's reason
    assert "VALIDATOR: " + reasons[2] in llm.prompts[3]
    assert "\n".join(good[2:]) in llm.prompts[3]


def test_valid_but_longer_is_sent_back_with_that_reason(task, spec):
    good = canonical_plan(spec).verbs()
    spare = next(f for f in spec.owners if f not in spec.order)
    longer = good + [f"PICK {spec.owners[spare]} {spare}"]
    llm = ScriptedLLM(["\n".join(longer), "\n".join(good)])
    result = plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm)
    assert result.replans == 1 and result.source == "llm"
    assert "valid but has 11 actions; the optimal plan has 10" in result.attempts[0].reason


def test_fallback_after_max_replans(task, spec):
    llm = ScriptedLLM(["nothing useful"] * 10)
    result = plan_with_llm(task, PlannerConfig(decoding="free", max_replans=2), llm=llm)
    assert result.source == "fallback" and result.replans == 2 and len(result.attempts) == 3
    assert result.valid and len(result.plan) == 10 and len(llm.prompts) == 3
    assert "using Fast Downward" in result.summary()


def test_guidance_reaches_the_prompts(task, spec):
    llm = ScriptedLLM(["x", canonical_plan(spec).text()])
    asked = []

    def operator(attempt, reason):
        asked.append((attempt, reason))
        return "start with bread_slice1"

    result = plan_with_llm(task, PlannerConfig(decoding="free"), guidance="be careful",
                           ask_guidance=operator, llm=llm)
    assert "OPERATOR GUIDANCE: be careful" in llm.prompts[0]
    assert "OPERATOR GUIDANCE: start with bread_slice1" in llm.prompts[1]
    assert asked == [(1, result.attempts[0].reason)]
    assert result.attempts[1].guidance == "start with bread_slice1"


def test_feasibility_reason_triggers_a_replan(task, spec):
    good = canonical_plan(spec).verbs()
    calls = []

    def reach(steps):
        calls.append(len(steps))
        return "unreachable: chad cannot reach (1.9, 0.4, 0.2)" if len(calls) == 1 else None

    llm = ScriptedLLM(["\n".join(good), "\n".join(good)])
    result = plan_with_llm(task, PlannerConfig(decoding="free"), feasibility=reach, llm=llm)
    assert result.replans == 1 and result.attempts[0].reason.startswith("unreachable")
    assert "VALIDATOR: unreachable" in llm.prompts[1]


def _applicable_by_validator(task, prefix: list[str]) -> set[str]:
    """Every typed grounding of every action that the validator accepts after ``prefix``:
    an oracle independent of the state decoder's simulator calls."""
    import itertools

    from sgdt.errors import SgdtError
    from sgdt.symbolic.validate import Checker, validate_steps
    from sgdt.symbolic.plan import parse_plan

    checker, out = Checker(task), set()
    for action in task.problem.actions:
        pools = [[o.name for o in task.problem.objects(p.type)] for p in action.parameters]
        for args in itertools.product(*pools):
            verb = " ".join([action.name.upper(), *args])
            try:
                steps = parse_plan("\n".join(prefix + [verb]), task, "<oracle>")
            except SgdtError:
                continue
            if validate_steps(task, steps, checker).failed_step is None:
                out.add(verb)
    return out


def test_state_decoding_offers_exactly_the_applicable_actions(task, spec):
    good = canonical_plan(spec).verbs()
    seen = []

    class Chooser(ScriptedLLM):
        def complete(self, prompt, grammar=None, **kwargs):
            options = {o.strip().strip('"') for o in
                       grammar.split("(", 1)[1].rsplit(")", 1)[0].split(" | ")}
            tail = prompt.rstrip("\n").split("\n")
            prefix = []
            while tail and tail[-1].split(" ", 1)[0] in ("PICK", "PUT"):
                prefix.insert(0, tail.pop())
            seen.append((prefix, options))
            return Completion(good[len(prefix)] + "\n", 1, 1, 0.0)  # follow the canonical plan

    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=0), llm=Chooser([]))
    assert result.source == "llm" and result.plan.verbs() == good
    assert len(seen) >= 3
    from sgdt.monitor.expect import expected_states
    from sgdt.symbolic.plan import parse_plan

    for prefix, options in seen:
        assert prefix == good[:len(prefix)]
        # applicable, less those back to a state already on the path (PUT-DOWN right after
        # its PICK): the decoder never revisits a state
        visited = expected_states(task, parse_plan("\n".join(prefix), task, "<prefix>"))
        fresh = {v for v in _applicable_by_validator(task, prefix)
                 if expected_states(task, parse_plan("\n".join(prefix + [v]), task,
                                                     "<next>"))[-1] not in visited}
        assert options == fresh, prefix


def test_unsolvable_problem_reports_without_calling_the_llm(task):
    text = task.problem_text.replace("(belongs-to bread_slice2 ", "(belongs-to bread_slice1 ")
    broken = parse_task(task.domain_text, text)
    llm = ScriptedLLM(["PICK"])
    with pytest.raises(UnsolvableError, match="no plan exists"):
        plan_with_llm(broken, PlannerConfig(decoding="free"), llm=llm)
    assert llm.prompts == []


def test_max_replans_zero_means_one_attempt_then_the_fallback(task, spec):
    llm = ScriptedLLM(["\n".join(canonical_plan(spec).verbs()[:-2])])  # stops two steps short
    result = plan_with_llm(task, PlannerConfig(decoding="free", max_replans=0), llm=llm)
    assert len(llm.prompts) == 1 and len(result.attempts) == 1
    assert result.source == "fallback" and result.replans == 0
    assert result.valid and len(result.plan) == result.optimal_length == len(canonical_plan(spec))
    assert "goal" in result.attempts[0].reason


def _options(grammar: str) -> list[str]:
    return sorted(o.strip().strip('"') for o in
                  grammar.split("(", 1)[1].rsplit(")", 1)[0].split(" | "))


def test_state_decoding_backs_out_of_a_dead_end(task, spec):
    """A chooser that first fills both grippers with foods from the top of the recipe: neither
    can be put, a dead end; the decoder pops back, refuses that choice, and still reaches the
    goal, with every attempt executable. (In the domain without put-down, which would let
    a gripper be emptied anywhere: there every state has a way on.)"""
    import re

    domain = re.sub(r"\s*;[^\n]*put-down[^\n]*", "", task.domain_text)
    domain = re.sub(r"\s*\(:action put-down.*?\(not \(holding \?r \?f\)\)\)\)", "", domain,
                    flags=re.S)
    task = parse_task(domain, task.problem_text)
    assert [a.name for a in task.problem.actions] == ["pick", "put"]
    top = list(reversed(spec.order))

    class Greedy(ScriptedLLM):
        def complete(self, prompt, grammar=None, **kwargs):
            self.prompts.append(prompt)
            opts = _options(grammar)
            picks = [o for o in opts if o.startswith("PICK")]
            # foods outside the recipe first (they can never be put), then the top of the stack
            rank = lambda o: top.index(o.split()[2]) if o.split()[2] in top else -1  # noqa: E731
            choice = min(picks, key=rank) if picks else opts[0]
            self.answers.append(choice)
            return Completion(choice + "\n", 1, 1, 0.0)

    llm = Greedy([])
    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=0), llm=llm)
    from sgdt.symbolic.validate import validate

    first = result.attempts[0]
    lines = first.text.splitlines()
    verdict = validate(task, first.text)
    assert verdict.valid  # reaches the goal, every step applies (longer than optimal here)
    assert llm.answers[0].split()[2] not in spec.order  # its first choice: a food never put
    assert lines[0] != llm.answers[0]  # that choice led to a dead end and was undone
    assert len(llm.prompts) > len(lines)  # the model was asked again after each back-out


def test_state_decoding_refuses_an_answer_outside_its_options(task):
    """A completion that is none of the offered actions (only a cut-off generation can write
    one under the choice grammar) ends the draft with a reason, never a step of it."""
    calls = []

    class Stubborn(ScriptedLLM):
        def complete(self, prompt, grammar=None, **kwargs):
            calls.append(prompt)
            return Completion("PICK nobody nothing\n", 1, 1, 0.0)  # never one of the options

    result = plan_with_llm(task, PlannerConfig(decoding="state", max_replans=0), llm=Stubborn([]))
    assert result.source == "fallback" and len(calls) == 1
    assert "not one of the applicable actions" in result.attempts[0].reason


class RecordingLLM(ScriptedLLM):
    """Also records the keyword arguments of every completion."""

    def __init__(self, answers, **attrs):
        super().__init__(answers)
        self.calls = []
        self.warmed = []
        for k, v in attrs.items():
            setattr(self, k, v)

    def complete(self, prompt, **kwargs):
        self.calls.append(kwargs)
        return super().complete(prompt, **kwargs)

    def warm_prefix(self, prefix):
        self.warmed.append(prefix)


def test_the_result_and_its_json_say_what_happened(task, spec):
    good = canonical_plan(spec).verbs()
    llm = ScriptedLLM(["PICK chad nothing", "\n".join(good)])
    result = plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm)
    d = result.to_dict()
    assert d["plan"] == good and d["valid"] is True and d["source"] == "llm"
    assert (d["optimal_length"], d["plan_length"], d["replans"]) == (10, 10, 1)
    assert (d["model"], d["adapter"], d["decoding"]) == ("scripted", None, "free")
    first, second = d["attempts"]
    assert first["valid"] is False and second["valid"] is True and first["plan_length"] is None
    assert second["plan_length"] == 10 and second["reason"] == "valid and optimal"
    assert second["completion_tokens"] == 35 and second["prompt_tokens"] > 100  # words
    assert first["guidance"] is None and first["seconds"] >= 0
    secs = sum(a.seconds for a in result.attempts)
    assert d["tokens_per_second"] == round((3 + 35) / secs, 2)
    assert result.first_attempt_correct is False
    assert result.summary().startswith("LLM plan: 10 steps (optimal 10), 2 attempt(s), "
                                       "1 replan(s), ")
    assert result.summary().endswith("s, model scripted, decoding free")
    llm = ScriptedLLM(["\n".join(good)])
    assert plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm).first_attempt_correct
    empty = PlanResult([], True, 0, "fallback", 0, [], 0.0)
    assert empty.tokens_per_second == 0.0 and not empty.first_attempt_correct
    assert empty.summary().startswith("all LLM attempts failed; using Fast Downward's optimal "
                                      "plan: 0 steps (optimal 0), 0 attempt(s), 0 replan(s)")


def test_a_free_draft_asks_for_a_bounded_answer_with_the_config(task, spec):
    llm = RecordingLLM([canonical_plan(spec).text()])
    plan_with_llm(task, PlannerConfig(decoding="free", temperature=0.3, seed=7), llm=llm)
    (kw,) = llm.calls
    # at most twice the optimal 10 actions, 14 tokens each, and a little slack
    assert kw["max_tokens"] == 14 * 20 + 8 and kw["grammar"] is None
    assert kw["stop"] == ["\n\n", "PDDL", "VALIDATOR"]
    assert (kw["temperature"], kw["seed"]) == (0.3, 7) and callable(kw["keep_going"])
    llm = RecordingLLM([canonical_plan(spec).text()])
    plan_with_llm(task, PlannerConfig(decoding="free", length_factor=0.05), llm=llm)
    assert llm.calls[0]["max_tokens"] == 14 * 2 + 8  # never fewer than two actions
    llm = RecordingLLM([canonical_plan(spec).text()])
    plan_with_llm(task, PlannerConfig(decoding="grammar"), llm=llm)
    assert llm.calls[0]["grammar"] is not None


def test_the_shared_prefix_is_warmed_up_to_the_problem(task, spec):
    from sgdt.planner.prompts import prompt_problem

    llm = RecordingLLM([canonical_plan(spec).text()])
    plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm)
    (prefix,) = llm.warmed
    assert llm.prompts[0].startswith(prefix) and "PDDL DOMAIN" in prefix
    assert llm.prompts[0][len(prefix):].startswith(prompt_problem(task))


def test_replans_carry_the_draft_or_no_plan_and_the_latest_guidance(task, spec):
    good = canonical_plan(spec).verbs()
    llm = ScriptedLLM(["", "PICK chad nothing", "PICK dave nothing", "\n".join(good)])
    answers = iter([None, "use dave first", None])
    asked = []

    def operator(number, reason):
        asked.append((number, reason))
        return next(answers)

    result = plan_with_llm(task, PlannerConfig(decoding="free"), guidance="go slow",
                           ask_guidance=operator, llm=llm)
    assert [n for n, _ in asked] == [1, 2, 3]
    assert [r for _, r in asked] == [a.reason for a in result.attempts[:3]]
    assert "(no plan)" in llm.prompts[1] and "OPERATOR GUIDANCE: go slow" in llm.prompts[1]
    assert "PICK chad nothing" in llm.prompts[2] and "use dave first" in llm.prompts[2]
    assert "use dave first" in llm.prompts[3]  # None from the operator keeps the last guidance
    assert [a.guidance for a in result.attempts] == ["go slow", "go slow", "use dave first",
                                                     "use dave first"]


def test_unknown_decoding_and_an_infeasible_fallback_are_refused(task, spec):
    with pytest.raises(InputError, match=re.escape("unknown decoding 'beam'; choose one of "
                                                   "free, grammar, state")):
        plan_with_llm(task, PlannerConfig(decoding="beam"), llm=ScriptedLLM([]))
    with pytest.raises(InputError, match=re.escape(
            "no feasible plan: even the optimal plan fails the feasibility check: too far")):
        plan_with_llm(task, PlannerConfig(decoding="free", max_replans=1),
                      feasibility=lambda steps: "too far", llm=ScriptedLLM([]))


def test_the_adapter_in_use_is_reported(task, spec, tmp_path):
    class Info:
        path = tmp_path / "adapter.gguf"

    llm = RecordingLLM([canonical_plan(spec).text()], adapter=Info())
    result = plan_with_llm(task, PlannerConfig(decoding="free"), llm=llm)
    assert result.adapter == str(tmp_path / "adapter.gguf") == result.to_dict()["adapter"]


def test_state_key_is_the_set_of_true_atoms(task, spec):
    from sgdt.planner.loop import _state_key
    from sgdt.symbolic.validate import simulator

    sim = simulator(task)
    root = sim.get_initial_state()
    steps = parse_plan("\n".join(canonical_plan(spec).verbs()[:2]), task, "<t>")
    state = root
    for s in steps:
        action = task.problem.action(s.action)
        params = [task.problem.object(a) for a in s.args]
        state = sim.apply(state, action, params)
    key = _state_key(state, task)
    first = canonical_plan(spec).verbs()[0].split()
    assert key != _state_key(root, task)
    assert any(str(atom) == f"on({first[2]}, cutting_board)" for atom in key)
    assert not any(str(atom) == f"on-table({first[2]})" for atom in key)
    assert any(str(atom) == f"gripper-free({first[1]})" for atom in key)  # put down again


def test_state_decoding_counts_tokens_and_asks_with_the_config(task, spec):
    good = canonical_plan(spec).verbs()
    kwargs = []

    class Chooser(ScriptedLLM):
        def complete(self, prompt, grammar=None, **kw):
            kwargs.append(kw)
            done = [line for line in prompt.rstrip("\n").split("\n")[-len(good):]
                    if line in good]
            return Completion(good[len(done)] + "\n", 3, 2, 0.0)

    config = PlannerConfig(decoding="state", max_replans=0, temperature=0.2, seed=7)
    result = plan_with_llm(task, config, llm=Chooser([]))
    (attempt,) = result.attempts
    assert result.source == "llm" and len(kwargs) >= 3
    assert (attempt.prompt_tokens, attempt.completion_tokens) == (3 * len(kwargs), 2 * len(kwargs))
    assert all(k == {"max_tokens": 32, "temperature": 0.2, "seed": 7} for k in kwargs)
    assert result.decoding == "state" == result.to_dict()["decoding"]


@pytest.mark.parametrize("temperature", [0.0, 0.2])
def test_greedy_state_decoding_asks_the_backends_choice_and_sampling_the_grammar(
        task, spec, temperature):
    """A backend with ``choose`` makes the greedy choice itself (no grammar: the real one
    walks the options' tokens); sampling keeps the choice grammar."""
    good = canonical_plan(spec).verbs()
    asked = {"choose": [], "complete": []}

    def step(prompt):
        done = [line for line in prompt.rstrip("\n").split("\n")[-len(good):] if line in good]
        return good[len(done)]

    class Choosing(ScriptedLLM):
        def choose(self, prompt, options):
            asked["choose"].append(sorted(options) == list(options))
            return Completion(step(prompt), 3, 2, 0.0)

        def complete(self, prompt, grammar=None, **kw):
            asked["complete"].append(grammar)
            return Completion(step(prompt) + "\n", 3, 2, 0.0)

    config = PlannerConfig(decoding="state", max_replans=0, temperature=temperature)
    result = plan_with_llm(task, config, llm=Choosing([]))
    assert result.source == "llm" and result.plan.verbs() == good
    used, unused = ("choose", "complete") if temperature == 0 else ("complete", "choose")
    assert len(asked[used]) >= 3 and not asked[unused]
    if temperature:
        assert all(g and g.startswith("root ::=") for g in asked["complete"])
    else:
        assert all(asked["choose"])  # the options come sorted: a fixed order

@pytest.mark.parametrize("temperature", [0.0, 0.2])
def test_greedy_grammar_decoding_walks_the_grammars_lines_and_sampling_keeps_the_grammar(
        task, spec, temperature):
    """Greedy grammar decoding asks the backend's ``choose`` a line at a time among every line
    the plan grammar allows (the end allowed after every line, and at a line's start once a
    line is written), stops where the model ends (at a line's start, or in place of a line's
    newline) or at the grammar's cap of lines; sampling decodes under the GBNF grammar."""
    from sgdt.planner.grammar import plan_lines
    from sgdt.planner.spelling import spelling

    good = canonical_plan(spec).verbs()
    assert len(good) == optimal_length(task)
    lines = plan_lines(task, spelling(task))
    assert set(good) <= set(lines) and len(lines) == len(set(lines))
    asked = {"choose": [], "complete": []}

    class Choosing(ScriptedLLM):
        def __init__(self, ends: str):
            super().__init__([])
            self.ends = ends  # "start": at the next line's start; "after": with the last line

        def choose(self, prompt, options, end=False, end_after=None):
            done = [line for line in prompt.rstrip("\n").split("\n")[-len(good):]
                    if line in good]
            asked["choose"].append((options == lines, end, end_after, len(done)))
            if len(done) == len(good):  # the plan is written: the model ends, or goes on
                return Completion("", 3, 0, 0.0, ended=True) if self.ends == "start" else \
                    Completion(good[0], 3, 2, 0.0)
            last = self.ends == "after" and len(done) == len(good) - 1
            return Completion(good[len(done)], 3, 2, 0.0, ended=last)

        def complete(self, prompt, grammar=None, **kw):
            asked["complete"].append(grammar)
            return Completion("\n".join(good), 3, 2, 0.0)

    config = PlannerConfig(decoding="grammar", max_replans=0, temperature=temperature)
    result = plan_with_llm(task, config, llm=Choosing("start"))
    assert result.source == "llm" and result.plan.verbs() == good
    if temperature:
        assert not asked["choose"] and asked["complete"][0].startswith("root ::= step")
        return
    assert not asked["complete"]
    # every line chosen among all of the grammar's lines; the end not at the first line's start
    assert asked["choose"] == [(True, k > 0, True, k) for k in range(len(good) + 1)]
    asked["choose"].clear()
    after = plan_with_llm(task, config, llm=Choosing("after"))  # ends in place of a newline
    assert after.plan.verbs() == good and len(asked["choose"]) == len(good)
    # a model that never ends stops at the grammar's cap of lines
    cap = max(2, int(len(good) * config.length_factor))
    longer = plan_with_llm(task, config, llm=Choosing("never"))
    assert len(longer.attempts[0].text.split("\n")) == cap
    assert longer.source == "fallback" and not asked["complete"]

    class Unwalkable(Choosing):  # tokens that span a newline: the GBNF grammar decodes
        def walks(self, options):
            return False

    asked["choose"].clear()
    masked = plan_with_llm(task, config, llm=Unwalkable("start"))
    assert masked.plan.verbs() == good and not asked["choose"]
    assert asked["complete"][0].startswith("root ::= step")


def test_without_a_decoding_the_planner_decodes_as_the_problems_family_says(
        task, spec, monkeypatch):
    """``PlannerConfig.decoding`` None (the default) is the family's ``planner_decoding``."""
    good = canonical_plan(spec).verbs()

    class Either(ScriptedLLM):
        def choose(self, prompt, options):
            done = [line for line in prompt.rstrip("\n").split("\n")[-len(good):]
                    if line in good]
            return Completion(good[len(done)], 3, 2, 0.0)

    free = plan_with_llm(task, PlannerConfig(), llm=Either(["\n".join(good)]))
    assert free.decoding == "free" == spec.family.planner_decoding and free.source == "llm"
    monkeypatch.setattr(type(spec.family), "planner_decoding", "state")
    state = plan_with_llm(task, PlannerConfig(), llm=Either([]))  # no free text: it chooses
    assert state.decoding == "state" and state.source == "llm" and state.plan.verbs() == good
    explicit = plan_with_llm(task, PlannerConfig(decoding="free"), llm=Either(["\n".join(good)]))
    assert explicit.decoding == "free"

def test_the_model_is_held_for_the_whole_session(task, spec):
    import threading

    held = []

    class Locked(ScriptedLLM):
        lock = threading.RLock()

        def complete(self, prompt, **kw):
            held.append(self.lock._is_owned())  # noqa: SLF001
            return super().complete(prompt, **kw)

    plan_with_llm(task, PlannerConfig(decoding="free", max_replans=1), llm=Locked(["x", "y"]))
    assert held == [True, True]


def test_the_fallback_keeps_the_decoding_and_times_add_up(task, spec):
    llm = ScriptedLLM(["PUT chad cheese cutting_board"])
    result = plan_with_llm(task, PlannerConfig(decoding="grammar", max_replans=0), llm=llm)
    assert result.source == "fallback" and result.decoding == "grammar"
    d = result.to_dict()
    assert d["decoding"] == "grammar" and d["seconds"] == round(result.seconds, 3)
    (attempt,) = result.attempts
    assert 0 <= attempt.seconds <= result.seconds
    from sgdt.symbolic.validate import validate

    verdict = validate(task, "PUT chad cheese cutting_board")
    assert len(verdict.unsatisfied) >= 2  # the reason lists them, "; " between them
    assert attempt.reason == verdict.reason + ": " + "; ".join(verdict.unsatisfied[:4])


def test_the_configured_model_is_loaded_when_none_is_given(task, spec, monkeypatch):
    import sgdt.planner.backend as backend

    asked = []

    def fake_load(model=None, **kw):
        asked.append((model, kw))
        return ScriptedLLM([canonical_plan(spec).text()])

    monkeypatch.setattr(backend, "load_llm", fake_load)
    config = PlannerConfig(decoding="free", model="/m/other.gguf", adapter="none", seed=5,
                           n_ctx=4096)
    result = plan_with_llm(task, config)
    assert result.source == "llm" and result.model == "scripted"
    # (with the shipped adapter of the problem's family as the default: sandwich's)
    assert asked == [("/m/other.gguf", {"n_ctx": 4096, "seed": 5, "adapter": "none",
                                        "default_adapter": "planner-lora"})]


def test_a_prompts_folder_of_the_users_replaces_the_shipped_templates(task, spec, tmp_path):
    import shutil

    from sgdt.data import data_dir

    folder = tmp_path / "my-prompts"
    shutil.copytree(data_dir("prompts"), folder)
    (folder / "system.txt").write_text("MY SYSTEM TEXT\n" + (folder / "system.txt").read_text())
    (folder / "replan.txt").write_text("MY REPLAN: $reason\n$guidance\n")
    good = canonical_plan(spec).text()
    llm = ScriptedLLM(["nothing", good])
    result = plan_with_llm(task, PlannerConfig(prompts=str(folder)), llm=llm)
    assert result.source == "llm" and result.replans == 1
    assert all(p.startswith("MY SYSTEM TEXT") for p in llm.prompts)
    assert "MY REPLAN: " in llm.prompts[1] and "MY REPLAN" not in llm.prompts[0]
    shipped = ScriptedLLM([good])
    plan_with_llm(task, PlannerConfig(), llm=shipped)
    assert "MY SYSTEM TEXT" not in shipped.prompts[0]


def test_a_prompts_folder_that_is_missing_or_incomplete_is_refused_first(task, tmp_path):
    llm = ScriptedLLM(["PICK"])
    with pytest.raises(InputError, match="prompts folder not found"):
        plan_with_llm(task, PlannerConfig(prompts=str(tmp_path / "none")), llm=llm)
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "system.txt").write_text("x")
    with pytest.raises(InputError, match="no plan.txt"):
        plan_with_llm(task, PlannerConfig(prompts=str(tmp_path / "half")), llm=llm)
    assert llm.prompts == []
