"""The closed loop's symbolic side: the scene as it is now, as the facts of a PDDL state.

``perceive`` grounds every predicate of a task's domain from the scene (item poses, grasps, the
stack on the cutting board, the bin's slots), ``state`` holds the facts and writes them as a
PDDL problem from the current state to the task's goal, and ``expect`` steps a plan through
unified-planning's simulator to say which facts each step should leave. Builds on ``sgdt.sim``
and ``sgdt.symbolic``.
"""
