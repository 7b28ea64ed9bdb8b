"""The neuro-symbolic planner: an LLM drafts the plan, the validator judges it, a failed or
non-optimal draft goes back with the validator's reason (up to ``max_replans`` times), and
Fast Downward's optimal plan is the fallback and the yardstick.

Decoding modes:
  free     plain generation, parsed tolerantly;
  grammar  only the domain's actions, with the right arity, over declared objects of the
           right types (a GBNF grammar from the grounded problem; greedy, one choice a line
           among the grammar's lines);
  state    one action at a time, choosing only among the actions applicable in the current
           symbolic state (unified-planning's simulator), so every draft is executable.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Callable, Optional

from sgdt.errors import InputError
from sgdt.planner.grammar import choice_grammar, plan_grammar, plan_lines
from sgdt.planner.parse import draft_monitor, parse_llm_plan
from sgdt.planner.prompts import (planning_messages, prompt_problem, prompts_folder,
                                  replan_message)
from sgdt.planner.spelling import PLAIN, Spelling, spelling
from sgdt.symbolic.pddl import UP_LOCK
from sgdt.symbolic.plan import Plan, Step
from sgdt.symbolic.solve import solve
from sgdt.symbolic.validate import simulator, validate_steps

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task

DECODINGS = ("free", "grammar", "state")
# A hook that judges a valid plan beyond PDDL (e.g. reachability): a reason, or None if fine.
FeasibilityCheck = Callable[[Plan], Optional[str]]
AskGuidance = Callable[[int, str], Optional[str]]


@dataclass
class PlannerConfig:
    """Settings of the LLM planner; each field's docstring is its help text."""

    decoding: Optional[str] = None
    """free, grammar (only the domain's actions over the problem's objects) or state (only
    the actions applicable in the current state); default: the problem family's (free; state
    for cube sorting). Free suits the shipped two-arm adapter and any capable model; the
    base 270M model alone needs state decoding."""
    model: Optional[str] = None
    """GGUF path; default $SGDT_MODEL, else the embedded Gemma 3 270M."""
    adapter: Optional[str] = None
    """LoRA adapter (GGUF path or folder); default the shipped one on the embedded model;
    "none" for the base model alone."""
    replan_adapter: Optional[str] = None
    """LoRA adapter (GGUF path or folder) for execution replans from a perceived mid-task
    state; default the shipped mid-task one (checkpoints/planner-lora-midtask) where --adapter
    is the default, else --adapter's; "same" for --adapter's."""
    guidance_adapter: Optional[str] = None
    """LoRA adapter (GGUF path or folder) of the guidance compiler, which writes the
    operator's guidance as edits of the problem; default the shipped one
    (checkpoints/guidance-lora)."""
    max_replans: int = 5
    """Replans after the first attempt; the paper allows five."""
    seed: int = 0
    """Sampling seed: with temperature 0, runs repeat exactly."""
    temperature: float = 0.0
    """0 is greedy decoding."""
    n_ctx: int = 8192
    """llama.cpp context length in tokens."""
    length_factor: float = 2.0
    """A draft may have at most this many times the optimal length (dead-end guard)."""
    timeout: float = 60.0
    """Seconds for Fast Downward (the yardstick and the fallback)."""
    speculative: bool = False
    """Speculative decoding from Fast Downward's optimal plan (greedy free or grammar
    decoding; state decoding writes one short choice at a time and does not use it): each
    drafted token is checked against the model's own choice, so plans come about 20 % sooner.
    Off by default: llama.cpp evaluates the drafted tokens as one batch, which rounds
    differently from one-token steps, and that flips a near tie in about 1 plan in 20."""
    prompts: Optional[str] = None
    """Folder of prompt templates used instead of the shipped ones (system.txt, plan.txt,
    replan.txt, context/): copy the shipped prompts/ folder and edit the copy."""


@dataclass
class Attempt:
    text: str
    valid: bool
    reason: str
    seconds: float
    prompt_tokens: int = 0
    completion_tokens: int = 0
    plan_length: Optional[int] = None
    guidance: Optional[str] = None


@dataclass
class PlanResult:
    """What the planner returns; ``to_dict`` is the JSON of ``sgdt plan --planner llm``."""

    plan: Plan
    valid: bool
    optimal_length: int
    source: str  # "llm" or "fallback"
    replans: int
    attempts: list[Attempt]
    seconds: float
    model: str = ""
    decoding: str = "free"
    adapter: Optional[str] = None
    extra: dict = field(default_factory=dict)

    @property
    def tokens_per_second(self) -> float:
        toks = sum(a.completion_tokens for a in self.attempts)
        secs = sum(a.seconds for a in self.attempts)
        return toks / secs if secs > 0 else 0.0

    @property
    def first_attempt_correct(self) -> bool:
        return bool(self.attempts) and self.attempts[0].valid

    def to_dict(self) -> dict:
        return {"plan": self.plan.verbs(), "valid": self.valid,
                "optimal_length": self.optimal_length, "plan_length": len(self.plan),
                "source": self.source, "replans": self.replans,
                "attempts": [asdict(a) for a in self.attempts], "seconds": round(self.seconds, 3),
                "model": self.model, "adapter": self.adapter, "decoding": self.decoding,
                "tokens_per_second": round(self.tokens_per_second, 2), **self.extra}

    def summary(self) -> str:
        how = ("LLM plan" if self.source == "llm" else
               "all LLM attempts failed; using Fast Downward's optimal plan")
        return (f"{how}: {len(self.plan)} steps (optimal {self.optimal_length}), "
                f"{len(self.attempts)} attempt(s), {self.replans} replan(s), "
                f"{self.seconds:.1f} s, model {self.model}, decoding {self.decoding}")


class Drafter:
    """Writes one draft for a conversation; the three decoding modes share the loop."""

    def __init__(self, llm, pddl: "Task", config: PlannerConfig, optimum: Plan,
                 spell: Spelling = PLAIN):
        self.llm, self.pddl, self.config, self.spell = llm, pddl, config, spell
        self.max_steps = max(2, int(len(optimum) * config.length_factor))
        self.reference = "\n".join(spell.lines(optimum)) if config.speculative else None
        self.grammar = (plan_grammar(pddl, self.max_steps, spell)
                        if config.decoding == "grammar" else None)
        # greedy grammar decoding walks the grammar's lines (LLM.choose) where the model's
        # tokens let it (else a choice grammar of every line would be slower than the plan's)
        self.lines = (plan_lines(pddl, spell) if config.decoding == "grammar"
                      and config.temperature == 0 and hasattr(llm, "choose") else None)
        if self.lines is not None and not getattr(llm, "walks", lambda lines: True)(self.lines):
            self.lines = None

    def draft(self, prompt: str) -> tuple[str, int, int, Optional[str]]:
        """(text, prompt tokens, completion tokens, failure reason or None)."""
        if self.config.decoding == "state":
            return self._draft_state(prompt)
        if self.lines is not None and prompt.endswith("\n"):
            return self._draft_lines(prompt)

        out = self.llm.complete(prompt, max_tokens=14 * self.max_steps + 8, grammar=self.grammar,
                                stop=["\n\n", "PDDL", "VALIDATOR"],
                                temperature=self.config.temperature, seed=self.config.seed,
                                keep_going=draft_monitor(self.pddl, self.max_steps,
                                                         spell=self.spell),
                                reference=self.reference)
        return out.text, out.prompt_tokens, out.completion_tokens, None

    def _draft_lines(self, prompt: str) -> tuple[str, int, int, Optional[str]]:
        """Greedy grammar decoding as one choice a line: each line the model's likeliest of
        the lines the plan grammar allows (:func:`plan_lines`), or the end where the grammar
        lets the text end (after any line, and at a line's start once a line is written), up
        to the grammar's ``max_steps`` lines and the token budget of a generated draft (where
        that cuts a line short, the line is left out). The grammar's own greedy decoding but
        for how a line is split into tokens (the grammar may pick another split of the same
        text), without masking the 262k-word vocabulary at every token."""
        keep_going = draft_monitor(self.pddl, self.max_steps, spell=self.spell)
        budget, allowed = 14 * self.max_steps + 8, set(self.lines)
        lines: list[str] = []
        p_tok = c_tok = 0
        while len(lines) < self.max_steps:
            out = self.llm.choose(prompt + "".join(line + "\n" for line in lines), self.lines,
                                  end=bool(lines), end_after=True)
            p_tok, c_tok = p_tok or out.prompt_tokens, c_tok + out.completion_tokens
            if out.text and out.text not in allowed:  # only a cut-off generation can do this
                return "\n".join(lines), p_tok, c_tok, (
                    f"the model wrote {out.text!r}, not one of the grammar's lines")
            # a line whose text fits the budget is kept, as generation cut before its newline
            if c_tok - (0 if out.ended else 1) > budget:
                break
            if out.text:
                lines.append(out.text)
            if out.ended or not keep_going("".join(line + "\n" for line in lines)):
                break
        return "\n".join(lines), p_tok, c_tok, None

    def _draft_state(self, prompt: str) -> tuple[str, int, int, Optional[str]]:
        """Depth-first over applicable actions, the model choosing at each state.

        A dead end (no applicable action into an unvisited state, or the length cap) pops
        the last action and asks the model again without it: visited states are closed for
        the whole draft, so an abandoned choice is not offered again and loops cannot happen.
        The model is asked at most ``budget`` times.
        """

        sim = simulator(self.pddl)
        root = sim.get_initial_state()
        closed = {_state_key(root, self.pddl)}
        stack = [(root, None)]  # (state, verb line that led here)
        budget, calls, backtracks = 4 * self.max_steps, 0, 0
        p_tok = c_tok = 0
        while True:
            state = stack[-1][0]
            lines = [line for _, line in stack[1:]]
            if sim.is_goal(state):
                return "\n".join(lines), p_tok, c_tok, None
            options = {}
            if len(lines) < self.max_steps:
                for action, params in sim.get_applicable_actions(state):
                    nxt = sim.apply(state, action, params)
                    verb = self.spell.write(Step(action.name, tuple(str(p) for p in params)))
                    if nxt is not None and _state_key(nxt, self.pddl) not in closed:
                        options[verb] = nxt
            if not options:
                if len(stack) == 1:
                    return "", p_tok, c_tok, ("dead end: no sequence of applicable actions "
                                              "reaches the goal within the length cap")
                stack.pop()
                backtracks += 1
                continue
            if calls >= budget:
                return "\n".join(lines), p_tok, c_tok, (
                    f"gave up after {calls} choices and {backtracks} backtracks from dead ends "
                    f"without reaching the goal")
            text = prompt + "".join(line + "\n" for line in lines)
            if len(options) == 1:
                choice = next(iter(options))
            else:
                out = self._choose(text, sorted(options))
                calls += 1
                p_tok, c_tok = p_tok + out.prompt_tokens, c_tok + out.completion_tokens
                choice = out.text.strip()
                if choice not in options:  # only a cut-off generation can do this
                    return "\n".join(lines), p_tok, c_tok, (
                        f"the model wrote {choice!r}, not one of the applicable actions")
            closed.add(_state_key(options[choice], self.pddl))
            stack.append((options[choice], choice))

    def _choose(self, text: str, options: list[str]):
        """The model's pick among ``options`` after ``text``: greedy, the backend's own
        choice where it has one (:meth:`sgdt.planner.backend.LLM.choose`, the grammar's
        choice but for how an option is split into tokens, without the grammar's cost);
        sampling, or a backend without it, under the choice grammar."""
        choose = getattr(self.llm, "choose", None)
        if choose is not None and self.config.temperature == 0:
            return choose(text, options)
        return self.llm.complete(text, max_tokens=32, grammar=choice_grammar(options),
                                 temperature=self.config.temperature, seed=self.config.seed)


def _state_key(state, pddl: "Task") -> frozenset:
    """The set of true ground atoms: a hashable identity of a symbolic state."""
    values = {}
    current = state
    while current is not None:  # UP states are chained dicts of changes
        for k, v in current._values.items():  # noqa: SLF001
            values.setdefault(k, v)
        current = current._father  # noqa: SLF001
    return frozenset(k for k, v in values.items() if v.is_true())


def _warm_shared_prefix(llm, prompt: str, pddl: "Task") -> None:
    """Load (or compute and save) the KV cache of the prompt's part before the problem: the
    system text and the domain, the same for every problem of a domain."""
    warm = getattr(llm, "warm_prefix", None)
    if warm is None:
        return

    at = prompt.find(prompt_problem(pddl))
    if at > 0:
        warm(prompt[:at])


def plan_with_llm(pddl: "Task", config: PlannerConfig | None = None, *,
                  guidance: str | None = None, ask_guidance: AskGuidance | None = None,
                  feasibility: FeasibilityCheck | None = None, llm=None) -> PlanResult:
    """Plan the parsed PDDL task ``pddl`` with the LLM; replan with the validator's reason; fall
    back to FD.

    ``llm`` may be any object with ``render``, ``complete`` and ``name`` (tests pass a
    scripted stand-in); by default the configured GGUF is loaded once per process. Safe to
    call from several threads: calls that share a model take turns holding it, and a call's
    result does not depend on what ran on the model before it.
    """

    config = config or PlannerConfig()
    if config.decoding is None:
        from sgdt.planner.adapter import family_decoding

        config = replace(config, decoding=family_decoding(pddl.problem_text))
    if config.decoding not in DECODINGS:
        raise InputError(f"unknown decoding {config.decoding!r}; choose one of "
                         f"{', '.join(DECODINGS)}")
    if config.prompts:
        prompts_folder(config.prompts)  # a wrong folder is refused before anything runs
    start = time.perf_counter()
    optimum = solve(pddl, "fast-downward-opt", config.timeout)  # raises if unsolvable
    if llm is None:
        from sgdt.planner.adapter import family_adapter
        from sgdt.planner.backend import load_llm

        llm = load_llm(config.model, n_ctx=config.n_ctx, seed=config.seed, adapter=config.adapter,
                       default_adapter=family_adapter(pddl.problem_text))

    # one session per model, and unified-planning's environment held for the validation
    # (always in this order: the model, then UP_LOCK)
    with getattr(llm, "lock", None) or contextlib.nullcontext(), UP_LOCK:
        return _plan_session(pddl, config, llm, optimum, start, guidance, ask_guidance,
                             feasibility)


def _plan_session(pddl: "Task", config, llm, optimum, start, guidance, ask_guidance, feasibility
                  ) -> PlanResult:
    """The drafts, checks and replans of :func:`plan_with_llm`, holding the model."""
    info = getattr(llm, "adapter", None)
    adapter = str(info.path) if info is not None else None
    folder = prompts_folder(config.prompts) if config.prompts else None
    system, first = planning_messages(pddl, guidance, folder)
    spell = spelling(pddl, folder)
    turns = [first]
    _warm_shared_prefix(llm, llm.render(system, turns), pddl)
    drafter = Drafter(llm, pddl, config, optimum.plan, spell)
    attempts: list[Attempt] = []
    current_guidance = guidance
    for number in range(config.max_replans + 1):
        t0 = time.perf_counter()
        text, p_tok, c_tok, failure = drafter.draft(llm.render(system, turns))
        attempt = Attempt(text, False, "", 0.0, p_tok, c_tok, guidance=current_guidance)
        parsed = parse_llm_plan(text, pddl, spell)
        if failure:
            attempt.reason = failure
        elif not parsed.ok:
            attempt.reason = parsed.reason()
        else:
            draft = parsed.plan
            verdict = validate_steps(pddl, draft)
            attempt.plan_length = len(draft)
            if not verdict.valid:  # told in the model's own spelling of the steps
                attempt.reason = spell.reword(verdict.reason, draft) + (
                    ": " + "; ".join(verdict.unsatisfied[:4]) if verdict.unsatisfied else "")
            elif len(draft) > optimum.length:
                attempt.reason = (f"the plan is valid but has {len(draft)} actions; the "
                                  f"optimal plan has {optimum.length}. Write a shorter plan.")
            else:
                extra = feasibility(draft) if feasibility else None
                extra = extra and spell.reword(extra, draft)
                attempt.valid = extra is None
                attempt.reason = extra or "valid and optimal"
        attempt.seconds = time.perf_counter() - t0
        attempts.append(attempt)
        if attempt.valid:
            return PlanResult(draft, True, optimum.length, "llm", number, attempts,
                              time.perf_counter() - start, llm.name, config.decoding, adapter)
        if number == config.max_replans:
            break
        if ask_guidance is not None:
            current_guidance = ask_guidance(number + 1, attempt.reason) or current_guidance
        turns = [first, text.strip() or "(no plan)",
                 replan_message(attempt.reason, current_guidance, folder)]
    fallback = optimum.plan
    if feasibility is not None and (why := feasibility(fallback)):
        raise InputError(f"no feasible plan: even the optimal plan fails the feasibility check:"
                         f" {why}")
    return PlanResult(fallback, True, optimum.length, "fallback", config.max_replans, attempts,
                      time.perf_counter() - start, llm.name, config.decoding, adapter)
