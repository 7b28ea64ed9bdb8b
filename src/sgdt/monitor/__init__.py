"""The closed loop's symbolic side: the scene as it is now, as the facts of a PDDL state.

``perceive`` grounds every predicate of a task's domain from the scene (item poses, grasps, and
through the family's ``tasks.Grounding`` the stack on the cutting board or the bin's slots),
``state`` holds the facts and writes them as a
PDDL problem from the current state to the task's goal, ``expect`` steps a plan through
unified-planning's simulator to say which facts each step should leave, ``watch`` is the
execution monitor that compares the two during an episode and replans from the perceived
state, and ``midtask`` poses problems from perceived mid-task states for the planner's
distillation. Builds on ``sgdt.sim``, ``sgdt.planner`` and ``sgdt.symbolic``.
"""
