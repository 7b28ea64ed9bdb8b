"""The symbolic layer: PDDL in, plans out, and the judge of both.

Reads typed STRIPS domains and problems (``pddl``, ``sexpr``), the one plan object and plans as
text (``plan``), the one problem object, a spec and its parsed PDDL together (``problem``),
validates a plan step by step with unified-planning (``validate``), plans optimally with Fast
Downward (``solve``) and generates the benchmark's problems (``problems``). This is the PDDL
side of the paper's neuro-symbolic planner (Section III-A: the validator and the fallback). It
imports no other layer of sgdt.
"""
