"""The physical layer: the arms (two, or three for cube sorting), a table and the rules that keep
their actions safe.

Rail-mounted arms shared by PyBullet and Pinocchio (``robots``), the table's layout
(``layout``), the scenes (``scene``) and what counts as a collision in them (``contacts``), the
coal collision model (``collision``), the
Gymnasium environments (``env``, registered by ``registration``), the encoder h(.) that turns a
subgoal into numbers (``encoder``), the rule-based constraint checker (``constraints``),
reachability (``reach``), what counts as placed (``success``), the disturbances a deployment
meets (``noise``: pose noise, tracking error, latency, varied physics; ``disturb``: items
dropped, knocked, moved, blocked or removed), the scripted expert that
makes demonstrations (``expert``) and GIF output (``gif``): the paper's Section III-B up to
the policy. Builds on ``sgdt.symbolic``.
"""
