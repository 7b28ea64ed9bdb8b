"""The LLM's argument order per domain (prompts/formats/): steps keep the domain's order, every
text the model reads or writes uses the format file's."""

from __future__ import annotations

import shutil

import pytest

from sgdt.data import data_dir
from sgdt.errors import InputError
from sgdt.planner.grammar import plan_grammar
from sgdt.planner.parse import draft_monitor, parse_llm_plan
from sgdt.planner.prompts import TWO_ARM_DOMAINS, action_formats, folder_sha256
from sgdt.planner.spelling import PLAIN, spelling
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import generate
from sgdt.symbolic.problems import canonical_plan
from conftest import ScriptedLLM


@pytest.fixture(scope="module")
def sort():
    return Problem(generate("sort", seed=10003, layout="roco"))


def test_sorting_is_written_cube_panel_robot_and_read_back_in_the_domains_order(sort):
    spell = spelling(sort.pddl)
    plan = canonical_plan(sort.spec)
    lines = spell.lines(plan)
    for step, line in zip(plan, lines):
        robot, cube, panel = step.args
        assert line == f"{step.action.upper()} {cube} {panel} {robot}"
    parsed = parse_llm_plan("\n".join(lines), sort.pddl, spell)
    assert parsed.ok and parsed.plan == plan
    # the domain's own order is refused in this spelling, with the type that is wrong
    wrong = parse_llm_plan(plan[0].verb(), sort.pddl, spell)
    assert not wrong.ok and "needs a cube there" in wrong.reason()
    assert action_formats(sort.pddl) == "PICK <cube> <panel> <robot>\nPUT <cube> <panel> <robot>"
    g = plan_grammar(sort.pddl, 4, spell)
    assert 'a-pick ::= "PICK" " " t-cube " " t-panel " " t-robot' in g
    assert draft_monitor(sort.pddl, 12, spell=spell)("\n".join(lines[:3]) + "\n")
    assert not draft_monitor(sort.pddl, 12, spell=spell)(plan[0].verb() + "\n")


def test_a_domain_without_a_format_file_keeps_its_order():
    from sgdt.symbolic.pddl import parse_task
    from sgdt.data import domain_path

    spec = generate("sandwich", items=5, seed=0)
    task = parse_task(domain_path(spec.domain).read_text(), spec.to_pddl())
    assert spelling(task) is PLAIN
    assert action_formats(task).splitlines()[0] == "PICK <robot> <food - surface>"


def test_state_decoding_offers_the_options_in_the_models_spelling(sort):
    from sgdt.planner.loop import PlannerConfig, plan_with_llm

    class Chooser(ScriptedLLM):
        """Answers each choice with the canonical plan's next step, as the model spells it."""

        def __init__(self, lines):
            super().__init__([])
            self.lines, self.grammars = list(lines), []

        def complete(self, prompt, **kwargs):
            from sgdt.planner.backend import Completion

            self.grammars.append(kwargs.get("grammar") or "")
            done = prompt.rsplit("PLAN:\n", 1)[1].count("\n")
            return Completion(self.lines[done] + "\n", 1, 1, 0.01)

    plan = canonical_plan(sort.spec)
    llm = Chooser(spelling(sort.pddl).lines(plan))
    result = plan_with_llm(sort.pddl, PlannerConfig(decoding="state", max_replans=0), llm=llm)
    assert result.source == "llm" and result.plan == plan
    offered = " ".join(llm.grammars)
    assert f'"{llm.lines[0]}"' in offered and f'"{plan[0].verb()}"' not in offered


def _copy_prompts(tmp_path):
    folder = tmp_path / "prompts"
    shutil.copytree(data_dir("prompts"), folder)
    return folder


def test_a_format_file_that_does_not_fit_its_domain_is_refused_by_file_and_line(tmp_path, sort):
    folder = _copy_prompts(tmp_path)
    path = folder / "formats" / "cube-sorting.txt"
    path.write_text("; a comment\npick ?c ?p ?r\nput ?c ?p\n")
    with pytest.raises(InputError, match=r"cube-sorting.txt:3: PUT must name each of its "
                                         r"parameters once \(\?r \?c \?p\), not \?c \?p"):
        spelling(sort.pddl, folder)
    path.write_text("stack ?c ?p ?r\n")
    with pytest.raises(InputError, match="'stack' is not an action of the domain cube-sorting"):
        spelling(sort.pddl, folder)
    path.write_text("pick ?r ?c ?p\n")  # the domain's own order: nothing to permute
    assert spelling(sort.pddl, folder) == PLAIN


def test_the_format_files_key_only_their_own_domains_prompt_hash(tmp_path):
    folder = _copy_prompts(tmp_path)
    two_arm, sorting = folder_sha256(folder), folder_sha256(folder, ("cube-sorting",))
    (folder / "formats" / "cube-sorting.txt").write_text("pick ?p ?c ?r\nput ?p ?c ?r\n")
    assert folder_sha256(folder) == two_arm == folder_sha256(None, TWO_ARM_DOMAINS)
    assert folder_sha256(folder, ("cube-sorting",)) != sorting


def test_reword_rewrites_whole_steps_once_even_where_a_spelling_is_another_steps_verb():
    from sgdt.planner.spelling import Spelling
    from sgdt.symbolic.plan import Step

    swap = Spelling({"move": (1, 0)})
    there, back = Step("move", ("a", "b")), Step("move", ("b", "a"))
    reason = "step 1 (MOVE a b) is fine; step 2 (MOVE b a) is not; UNMOVE a b is no step"
    assert swap.reword(reason, [there, back]) == (
        "step 1 (MOVE b a) is fine; step 2 (MOVE a b) is not; UNMOVE a b is no step")
    assert PLAIN.reword(reason, [there, back]) == reason
