"""The symbolic layer: PDDL in, plans out, and the judge of both.

Reads typed STRIPS domains and problems (``pddl``, ``sexpr``), reads and writes plans (``plan``),
validates a plan step by step with unified-planning (``validate``), plans optimally with Fast
Downward (``solve``) and generates the benchmark's problems (``problems``). This is the PDDL
side of the paper's neuro-symbolic planner (Section III-A, Algorithm 1's validator and
fallback). It imports no other layer of sgdt.
"""
