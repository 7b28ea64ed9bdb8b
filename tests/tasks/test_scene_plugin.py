"""A task family's simulator and perception sides as plug-ins (sgdt.sim.tasks,
sgdt.monitor.tasks): a family registered from outside the package, with its own scene, runs in
the env, the encoder, the expert, the constraint rules, the reachability check, the success
check and perception, none of which names it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sgdt.errors import InputError
from sgdt.sim.tasks import SceneTask, scene_task
from sgdt.symbolic.tasks import register, unregister

pytestmark = pytest.mark.sim

NAME = "sandwich-far"
GROUNDED: list = []  # the families FarGrounding.places was asked for
BOARD_AT = (0.05, 0.56, 0.16)  # the cutting board moved 5 cm along x and 6 cm along y


def _families():
    from sgdt.tasks.sandwich.monitor import SandwichGrounding
    from sgdt.tasks.sandwich.sim import SandwichScene
    from sgdt.tasks.sandwich.symbolic import Sandwich

    class FarSandwich(Sandwich):
        """Sandwich making on a table whose board lies elsewhere: the same PDDL domain."""

        name = NAME
        scene = f"{__name__}:FarScene"
        perception = f"{__name__}:FarGrounding"

        def generate(self, seed: int = 0, **options):
            return dataclasses.replace(super().generate(seed, **options), task=NAME)

    class FarScene(SandwichScene):
        name = NAME
        rules = None  # the plug-in's own rule file (the fixture writes it)

        def build(self, scene) -> None:
            from sgdt.sim.layout import BOARD_HALF

            scene.add_fixture("cutting_board", BOARD_AT, BOARD_HALF, (0.3, 0.6, 0.3))

        def places(self):
            from sgdt.sim.layout import BOARD_HALF

            return {"cutting_board": (BOARD_AT[0], BOARD_AT[1], BOARD_AT[2] + BOARD_HALF[2])}

        def rules_file(self):
            return self.rules

    class PlainScene(SandwichScene):
        """The same family's scene registered again: the built-in board."""

        name = NAME

        def rules_file(self):
            return FarScene.rules

    class FarGrounding(SandwichGrounding):
        name = NAME

        def places(self, look, spec, loose, facts, reaches, robots=()):
            GROUNDED.append(spec.task)  # this family's own grounding was asked
            return super().places(look, spec, loose, facts, reaches, robots)

    return FarSandwich, FarScene, PlainScene, FarGrounding


FarSandwich, FarScene, PlainScene, FarGrounding = _families()


@pytest.fixture
def far(tmp_path, monkeypatch):
    from sgdt.sim.constraints import rules_path

    path = tmp_path / "far.toml"
    path.write_text(rules_path("sandwich").read_text().replace('task = "sandwich"',
                                                                f'task = "{NAME}"'))
    monkeypatch.setattr(FarScene, "rules", path)
    register(NAME, f"{__name__}:FarSandwich")
    yield path
    unregister(NAME)


def test_a_family_with_its_own_scene_runs_through_the_core_untouched(far, monkeypatch):
    from sgdt.monitor.perceive import perceive
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode
    from sgdt.sim.reach import check_reach
    from sgdt.symbolic.problems import canonical_plan, generate

    spec = generate(NAME, items=5, seed=4)
    assert spec.task == NAME and scene_task(NAME).robots == ("chad", "dave")
    assert check_reach(spec, canonical_plan(spec)) == []
    env = CollabEnv(task=NAME, items=5)
    try:
        assert env.rules.source == str(far)  # the plug-in's own rules
        report = run_episode(env, seed=4)
        # the scene built the plug-in's board, and reads its top where the plug-in says
        assert np.allclose(env.scene.boxes["cutting_board"][0], BOARD_AT)
        assert np.allclose(env.scene.top("cutting_board"), FarScene().places()["cutting_board"])
        # the encoder aimed the first PUT at the moved board, and the stack stands on it
        first_put = next(sg for sg in env.subgoals if sg.verb == "PUT")
        assert first_put.target == "cutting_board"
        assert np.allclose(first_put.point[:2], BOARD_AT[:2])
        assert report["success"] and report["subgoal_rate"] == 1.0
        bottom = env.scene.position(spec.order[0])
        assert np.hypot(*(bottom[:2] - np.array(BOARD_AT[:2]))) < 0.03
        # the closed loop reads the family's stack through its perception plug-in, on the
        # moved board: every item on the one before it, the last one the top
        GROUNDED.clear()
        state = perceive(env)
        assert GROUNDED == [NAME]
        assert state.missing == state.blocked == state.unreachable == ()
        problem = state.to_problem(spec)  # the replan's problem, in the domain's own terms
        assert f"(top {spec.order[-1]})" in problem and "(next-item" in problem
        below = "cutting_board"
        for item in spec.order:
            assert state.holds("on", item, below), (item, below)
            below = item
        assert state.holds("top", spec.order[-1])
        assert {f[0] for f in state.of("on-table")} == set(spec.objects) - set(spec.order)
        assert state.holds("next-item", spec.order[0], "cutting_board")  # its static facts
        # a family without perception: said, never read as another domain
        monkeypatch.setattr(FarSandwich, "perception", "")
        with pytest.raises(InputError, match="sandwich-far task has none yet"):
            perceive(env)
    finally:
        env.close()


def test_a_family_registered_again_gets_its_new_scene(far, monkeypatch):
    assert isinstance(scene_task(NAME), FarScene)
    monkeypatch.setattr(FarSandwich, "scene", f"{__name__}:PlainScene")
    assert isinstance(scene_task(NAME), PlainScene)  # no stale scene from before


def test_block_needs_slots_of_the_family(far, monkeypatch):
    from sgdt.sim.disturb import Disturb

    with pytest.raises(InputError, match="the sandwich task has no slots"):
        Disturb.parse("block").check_task(NAME)  # the sandwich scene's own reason
    monkeypatch.setattr(FarScene, "refused_disturbances", {})
    with pytest.raises(InputError, match="sandwich-far task has none"):
        Disturb.parse("block").check_task(NAME)  # no reason given: no slots, no block
    Disturb.parse("knock,drop").check_task(NAME)
    Disturb.parse("block").check_task("grocery")


def test_a_family_without_a_scene_is_refused_with_the_way_out(monkeypatch):
    from sgdt.sim.env import CollabEnv
    from sgdt.tasks.sort.symbolic import Sort

    monkeypatch.setattr(Sort, "scene", "")  # sorting as it was before its PyBullet scene
    with pytest.raises(InputError, match="sort task has no PyBullet scene.*simulate --sim rocobe"):
        CollabEnv(task="sort")
    with pytest.raises(InputError, match="unknown task 'stack'"):
        CollabEnv(task="stack")


def test_a_scene_that_cannot_be_loaded_is_named(far, monkeypatch):
    monkeypatch.setattr(FarSandwich, "scene", "sgdt.tasks.nowhere:Nothing")
    with pytest.raises(InputError, match="cannot be loaded: ModuleNotFoundError"):
        scene_task(NAME)
    monkeypatch.setattr(FarSandwich, "scene", f"{__name__}:SceneTask")  # not named for it
    with pytest.raises(InputError, match="is not a SceneTask named"):
        scene_task(NAME)


def test_the_built_in_scenes_say_what_the_env_used_to_branch_on():
    sandwich, grocery = scene_task("sandwich"), scene_task("grocery")
    assert isinstance(sandwich, SceneTask) and sandwich.robots == ("chad", "dave")
    assert grocery.robots == ("alice", "bob")
    assert set(sandwich.places()) == {"cutting_board"}
    assert len(grocery.places()) == 6 and all(p.startswith("bin_") for p in grocery.places())
    assert grocery.square_release and not sandwich.square_release
    assert "block" in sandwich.refused_disturbances and not grocery.refused_disturbances


def test_a_family_says_which_generator_options_and_checkpoint_it_has(monkeypatch):
    from sgdt.errors import ResourceError
    from sgdt.pipeline import default_checkpoint
    from sgdt.symbolic.tasks import family

    given = dict(items=8, recipe=None, change=1, unseen=False, layout="roco")
    assert family("sandwich").take(**given) == dict(items=8, recipe=None, change=1,
                                                     unseen=False)
    assert family("grocery").take(**given) == {} and family("grocery").items_of(5) == 6
    assert family("sort").take(**given) == {"layout": "roco"} and family("sort").items_of(5) == 3
    assert family("sandwich").items_of(5) == 5
    assert default_checkpoint("grocery").name == "grocery"
    assert default_checkpoint("sandwich").name == "default"
    assert default_checkpoint("sort").name == "sort"
    from sgdt.tasks.sort.symbolic import Sort

    monkeypatch.setattr(Sort, "gcdt_checkpoint", "")
    with pytest.raises(ResourceError, match="no GCDT is shipped for the sort task"):
        default_checkpoint("sort")


def test_a_grounding_that_cannot_be_loaded_is_named(far, monkeypatch):
    from sgdt.monitor.tasks import Grounding, grounding

    assert isinstance(grounding(NAME), FarGrounding)
    monkeypatch.setattr(FarSandwich, "perception", "sgdt.tasks.nowhere:Nothing")
    with pytest.raises(InputError, match="cannot be loaded: ModuleNotFoundError"):
        grounding(NAME)
    monkeypatch.setattr(FarSandwich, "perception", "sgdt.tasks.sandwich.monitor:"
                        "SandwichGrounding")  # a Grounding, but the sandwich family's
    with pytest.raises(InputError, match="is not a Grounding named 'sandwich-far'"):
        grounding(NAME)
    assert Grounding.name == ""


def test_each_shipped_grounding_names_its_domain_s_predicates():
    from sgdt.data import domain_path
    from sgdt.monitor.tasks import grounding
    from sgdt.symbolic.pddl import load_task
    from sgdt.symbolic.problems import generate

    for name in ("sandwich", "grocery"):
        spec = generate(name, seed=1)
        task = load_task(domain_path(spec.domain), spec.to_pddl())
        declared = {f.name for f in task.problem.fluents}
        assert set(grounding(name).predicates) == declared, name
        assert grounding(name).static <= declared
