"""The guidance language: edits read and refused by name, applied to a problem so that Fast
Downward's plans obey them, contradictions and impossible guidance refused with a reason,
and an independent check of a plan against the edits."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgdt.errors import EXIT_INVALID, InputError
from sgdt.symbolic.guidance import (Edit, GuidanceRefused, Vocabulary, apply, check_solvable,
                                    constrain, format_edits, parse_edits, violations)
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import BIN_SLOTS, canonical_plan, generate
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.solve import solve
from sgdt.symbolic.validate import validate_steps


def grocery(seed=10003):
    return Problem(generate("grocery", seed=seed))


def sandwich(seed=10003, items=5):
    return Problem(generate("sandwich", items=items, seed=seed))


def edits(problem, text):
    return parse_edits(text, Vocabulary.of(problem.spec))


def test_edits_round_trip_and_say_themselves_in_words():
    p = grocery()
    e = edits(p, "place MILK bin_back_left\n\nFIRST bob\n")
    assert e == (Edit("PLACE", ("milk", "bin_back_left")), Edit("FIRST", ("bob",)))
    assert edits(p, format_edits(e)) == e
    assert [x.words() for x in e] == ["the milk goes into bin_back_left", "Bob goes first"]


@pytest.mark.parametrize("text, words", [
    ("FLY milk", "unknown edit 'FLY'"),
    ("PLACE milk", "takes 2 argument(s)"),
    ("PLACE milk fridge", "'fridge' is not a slot of this problem"),
    ("ASSIGN milk dave", "'dave' is not a robot of this problem (its robots: alice, bob)"),
    ("REPLACE milk apple", "REPLACE is not an edit of a grocery problem"),
    ("UNKNOWN Fridge!", "UNKNOWN takes one word"),
])
def test_a_line_that_is_not_an_edit_of_this_problem_is_named(text, words):
    with pytest.raises(InputError, match="line 1|:1:") as info:
        edits(grocery(), text)
    assert words in str(info.value)


def test_place_and_avoid_become_facts_that_fast_downward_obeys():
    p = grocery()
    e = edits(p, "PLACE milk bin_back_left")
    changed = apply(p, e)
    assert "(in milk bin_back_left)" in changed.pddl.problem_text
    plan = solve(changed.pddl).plan
    assert "PUT alice milk bin_back_left" in plan.verbs()
    assert violations(plan, e) == []
    # the unguided canonical plan fills the front row first: it disobeys
    assert violations(canonical_plan(p.spec), e) == ["the milk is not put into bin_back_left"]


def test_order_edits_change_the_problems_chain_and_the_spec():
    p = grocery()  # order: bread apple soda_can cereal milk banana, alice first
    changed = apply(p, edits(p, "FIRST bob\nOMIT cereal"))
    assert changed.spec.order[0] == "apple" and "cereal" not in changed.spec.order
    assert changed.spec.owners[changed.spec.order[0]] == "bob"
    plan = solve(changed.pddl).plan
    assert len(plan) == 2 * len(changed.spec.order) == 10
    assert violations(plan, changed.edits + edits(p, "FIRST bob\nOMIT cereal")) == []
    s = sandwich()  # bread_slice1 bacon cheese tomato bread_slice2
    moved = apply(s, edits(s, "BEFORE tomato cheese"))
    assert moved.spec.order == ("bread_slice1", "bacon", "tomato", "cheese", "bread_slice2")
    assert "(next-item cheese tomato)" in moved.pddl.problem_text
    swapped = apply(s, edits(s, "REPLACE bacon ham\nOMIT tomato"))
    assert swapped.spec.order == ("bread_slice1", "ham", "cheese", "bread_slice2")
    assert violations(solve(swapped.pddl).plan, edits(s, "REPLACE bacon ham\nOMIT tomato")) \
        == []


def test_an_assignment_is_checked_by_the_reach_hook():
    s = sandwich()  # tomato lies on chad's side
    asked = []

    def reaches(spec, item, robot):
        asked.append((item, robot, spec.owners[item]))
        return "outside its workspace" if robot == "dave" else None

    with pytest.raises(GuidanceRefused, match="dave cannot take the tomato: outside"):
        apply(s, edits(s, "ASSIGN tomato dave"), reaches)
    assert asked == [("tomato", "dave", "dave")]  # asked of the changed spec
    changed = apply(grocery(), edits(grocery(), "ASSIGN milk bob"))
    assert "(belongs-to milk bob)" in changed.pddl.problem_text
    assert "PICK bob milk" in solve(changed.pddl).plan.verbs()


@pytest.mark.parametrize("family, text, reason", [
    ("grocery", "UNKNOWN fridge", "no edit of this problem says ('fridge')"),
    ("grocery", "PLACE milk bin_back_left\nPLACE apple bin_back_left",
     "puts both the milk and the apple into bin_back_left"),
    ("grocery", "PLACE milk bin_back_left\nPLACE milk bin_front_left",
     "puts the milk into both"),
    ("grocery", "AVOID bin_back_left\nPLACE milk bin_back_left", "both avoids bin_back_left"),
    ("grocery", "OMIT milk\nPLACE milk bin_back_left", "it is not in the packing"),
    ("grocery", "FIRST alice\nFIRST bob", "both alice and bob going first"),
    ("grocery", "FIRST bob\nBEFORE milk apple", "bob cannot go first"),
    ("grocery", "BEFORE milk apple\nBEFORE apple milk", "contradict each other"),
    ("grocery", "ASSIGN milk alice\nASSIGN milk bob", "gives the milk to both"),
    ("sandwich", "FIRST chad", "chad cannot go first: the bread_slice1, which dave handles"),
    ("grocery", "OMIT milk\nASSIGN milk bob", "bob cannot take the milk: it is not in the"),
    ("sandwich", "REPLACE ham beef_patty", "the ham is not in the recipe"),
    ("sandwich", "BEFORE cheese cheese", "before itself"),
    ("sandwich", "OMIT bacon\nREPLACE tomato bacon", "both leaves out the bacon and uses it"),
    ("sandwich", "REPLACE tomato ham\nREPLACE ham beef_patty", "the ham both comes in and goes"),
])
def test_guidance_that_cannot_be_followed_is_refused_with_its_reason(family, text, reason):
    p = grocery() if family == "grocery" else sandwich()
    with pytest.raises(GuidanceRefused) as info:
        apply(p, edits(p, text))
    assert reason in str(info.value)
    assert info.value.exit_code == EXIT_INVALID
    assert "\n" not in str(info.value)


def test_unsolvable_guidance_is_refused_by_fast_downward_with_the_count():
    p = grocery()
    changed = apply(p, edits(p, "AVOID bin_back_left"))  # 6 items, 5 free slots
    with pytest.raises(GuidanceRefused, match="leaves 5 slot.s. for 6 items"):
        check_solvable(changed)
    fewer = apply(p, edits(p, "AVOID bin_back_left\nOMIT cereal"))
    assert check_solvable(fewer) == 10
    assert violations(solve(fewer.pddl).plan, edits(p, "AVOID bin_back_left")) == []


def test_edits_that_apply_lets_through_but_no_plan_obeys_are_refused():
    """The last net: Fast Downward's optimal plan of the changed problem is checked against
    the edits themselves; were apply ever to miss a contradiction, it is refused here (the
    changed problem below takes one of the two edits, as a missed contradiction would)."""
    s = sandwich()
    bad = edits(s, "REPLACE tomato ham\nREPLACE ham beef_patty")
    changed = apply(s, bad[:1])
    with pytest.raises(GuidanceRefused, match="contradict each other: in the best plan"):
        check_solvable(changed, edits=bad)
    assert check_solvable(changed) == 10  # without the edits to check, nothing is wrong


def test_constrain_is_idempotent_and_applies_to_any_problem_text():
    p = grocery()
    e = edits(p, "PLACE milk bin_back_left\nAVOID bin_front_left\nASSIGN milk bob")
    once = constrain(p.spec.to_pddl(), e)
    assert constrain(once, e) == once
    assert "(slot-free bin_front_left)" not in once and "(belongs-to milk bob)" in once
    assert once.count("(in milk bin_back_left)") == 1
    with pytest.raises(InputError, match=":goal"):
        constrain("(define (problem x))", e)


def test_violations_catch_each_kind_of_disobedience():
    s = sandwich()
    plan = canonical_plan(s.spec)  # dave: bread_slice1 bacon cheese; chad: tomato bread_slice2
    ok = edits(s, "FIRST dave\nBEFORE bacon tomato\nASSIGN tomato chad\nOMIT ham")
    assert violations(plan, ok) == []
    bad = edits(s, "FIRST chad\nBEFORE tomato bacon\nASSIGN tomato dave\nOMIT cheese\n"
                   "REPLACE bacon ham")
    assert violations(plan, bad) == [
        "dave places first, not chad", "the tomato is not placed before the bacon",
        "the tomato is picked by another arm than dave", "the cheese is used",
        "the ham does not take the bacon's place"]
    g = grocery()
    assert violations(canonical_plan(g.spec), edits(g, "AVOID bin_front_left")) == [
        "an item is put into bin_front_left"]


GROCERY_EDITS = st.one_of(
    st.builds(lambda i, s: f"PLACE {i} {s}", st.sampled_from(generate("grocery").order),
              st.sampled_from(BIN_SLOTS)),
    st.builds(lambda i, r: f"ASSIGN {i} {r}", st.sampled_from(generate("grocery").order),
              st.sampled_from(("alice", "bob"))),
    st.builds(lambda i, j: f"BEFORE {i} {j}", st.sampled_from(generate("grocery").order),
              st.sampled_from(generate("grocery").order)),
    st.builds(lambda r: f"FIRST {r}", st.sampled_from(("alice", "bob"))),
    st.builds(lambda i: f"OMIT {i}", st.sampled_from(generate("grocery").order)),
    st.builds(lambda s: f"AVOID {s}", st.sampled_from(BIN_SLOTS)),
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines=st.lists(GROCERY_EDITS, min_size=1, max_size=3), seed=st.integers(10000, 10099))
def test_every_accepted_guidance_yields_plans_that_obey_it(lines, seed):
    """Compliance by construction: whatever edits are accepted, Fast Downward's optimal plan
    of the changed problem is valid for it and obeys every edit by the independent check."""
    p = grocery(seed)
    e = edits(p, "\n".join(lines))
    try:
        changed = apply(p, e)
        check_solvable(changed)
    except GuidanceRefused:
        return
    plan = solve(changed.pddl).plan
    assert validate_steps(changed.pddl, plan).valid
    assert violations(plan, e) == []


def test_order_constraints_are_met_in_any_order_they_are_given():
    s = sandwich(seed=1, items=8)
    one = apply(s, edits(s, "BEFORE tomato bacon\nBEFORE bacon ham"))
    two = apply(s, edits(s, "BEFORE bacon ham\nBEFORE tomato bacon"))
    assert one.spec.order == two.spec.order
    order = one.spec.order
    assert order.index("tomato") < order.index("bacon") < order.index("ham")
    with pytest.raises(GuidanceRefused, match="contradict each other: the tomato before the "
                                              "bacon; the bacon before the tomato"):
        apply(s, edits(s, "BEFORE tomato bacon\nBEFORE bacon tomato\nBEFORE cheese ham"))
    g = grocery(3)  # leaving an item out, then the turns: the same at once or one by one
    both = apply(g, edits(g, "OMIT soda_can\nFIRST alice"))
    apart = apply(apply(g, edits(g, "OMIT soda_can")), edits(g, "FIRST alice"))
    assert both.spec.order == apart.spec.order


def test_a_sandwich_arm_goes_first_by_placing_first():
    """Either arm may pick at any time, so going first means placing the first food: Fast
    Downward's optimum may have the other arm pick early, and obeys FIRST all the same."""
    s = sandwich(seed=0)
    robot = s.spec.owners[s.spec.order[0]]
    changed = apply(s, edits(s, f"FIRST {robot}"))
    assert check_solvable(changed, edits=changed.edits) == len(canonical_plan(s.spec))


def test_later_guidance_cannot_silently_undo_earlier_guidance():
    g = grocery(3)
    ordered = apply(g, edits(g, "BEFORE banana soda_can"))
    assert check_solvable(ordered, edits=ordered.edits)
    turned = apply(ordered, edits(g, "FIRST alice"))  # the turns again would put banana last
    assert turned.edits == ordered.edits + edits(g, "FIRST alice")
    assert turned.spec.order.index("banana") > turned.spec.order.index("soda_can")
    with pytest.raises(GuidanceRefused, match="contradict each other: .* the banana is not "
                                              "placed before the soda_can"):
        check_solvable(turned, edits=turned.edits)


def test_guidance_on_a_problem_without_its_scene_is_refused():
    from sgdt.symbolic.problem import strip_layout

    text = strip_layout(generate("grocery", seed=3).to_pddl())
    with pytest.raises(GuidanceRefused, match="layout lines"):
        apply(Problem.load(text), edits(grocery(3), "PLACE milk bin_back_left"))


def test_guidance_adds_up_over_an_episode():
    """Edits given later apply to the problem as earlier guidance left it: the facts stay and
    a left-out item stays out when the turns are recomputed."""
    p = grocery()
    once = apply(p, edits(p, "OMIT cereal\nPLACE milk bin_back_left"))
    twice = apply(once, edits(p, "FIRST bob"))
    assert "cereal" not in twice.spec.order and twice.spec.owners[twice.spec.order[0]] == "bob"
    assert twice.edits == once.edits + edits(p, "FIRST bob")
    plan = solve(twice.pddl).plan
    assert violations(plan, edits(p, "OMIT cereal\nPLACE milk bin_back_left\nFIRST bob")) == []


def test_an_item_left_out_while_held_is_put_back_on_the_table():
    # "leave out the cheese" while Dave carries it: the replan from that state puts it down
    # (without the goal fact it would leave the arm holding it, and the sandwich unfinished)
    p = sandwich(seed=10000, items=8)
    item = next(i for i in p.spec.order[1:-1])
    robot = p.spec.owners[item]
    held = apply(p, edits(p, f"OMIT {item}")).pddl.problem_text
    assert held.count(f"(on-table {item})") == 2  # the init's fact and the goal's
    held = held.replace(f"(on-table {item})", f"(holding {robot} {item})", 1) \
        .replace(f"(gripper-free {robot})", "", 1)
    plan = solve(parse_task(p.pddl.domain_text, held)).plan
    assert ("put-down", (robot, item)) in [(s.action.lower(), s.args) for s in plan]
    assert not [s for s in plan if s.action.lower() == "put" and s.args[1] == item]
