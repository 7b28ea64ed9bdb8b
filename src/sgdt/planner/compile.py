"""The guidance compiler: the LLM writes an operator's words as edits of the problem
(:mod:`sgdt.symbolic.guidance`), under a grammar generated from the problem's objects so
that every output parses; the symbolic layer applies them and Fast Downward checks that the
changed problem is solvable. Unknown, contradictory or unsolvable guidance is refused
(:class:`~sgdt.symbolic.guidance.GuidanceRefused`, one line) before anything moves, and so
is guidance whose edits name an object the words do not (:func:`unnamed`: the model guessed).

The compiler's model is the embedded Gemma with its own LoRA adapter
(``checkpoints/guidance-lora``, trained by ``sgdt distill-planner --compile-share 1``); its
prompt is ``prompts/compile.txt`` (a ``--prompts`` folder may hold its own).
"""

from __future__ import annotations

import contextlib
import difflib
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional

from sgdt.errors import InputError
from sgdt.planner.grammar import _literal
from sgdt.planner.prompts import render
from sgdt.symbolic.guidance import (KINDS, Edit, GuidanceRefused, ReachCheck, Vocabulary,
                                    apply, check_solvable, parse_edits)

if TYPE_CHECKING:
    from sgdt.symbolic.problem import Problem

DEFAULT_COMPILER_ADAPTER = "guidance-lora"  # checkpoints/guidance-lora/adapter.gguf
ANSWER = "EDITS:\n"
MAX_EDITS = 4
MAX_GUIDANCE_CHARS = 500
HELP = {
    "PLACE": "PLACE item slot: the item goes into that slot",
    "ASSIGN": "ASSIGN item robot: that robot handles the item",
    "BEFORE": "BEFORE item item: the first item is placed before the second",
    "FIRST": "FIRST robot: that robot goes first",
    "OMIT": "OMIT item: the item is left out",
    "REPLACE": "REPLACE item item: the second item takes the first item's place",
    "AVOID": "AVOID slot: no item goes into that slot",
    "UNKNOWN": "UNKNOWN word: the guidance names something not listed here",
}
# (the compiled guidance) -> whether the operator confirms it
Confirm = Callable[["Compiled"], bool]


@dataclass
class Compiled:
    """Guidance compiled into edits, and the problem they change."""

    guidance: str
    edits: tuple[Edit, ...]
    problem: "Problem"
    optimal_length: int
    seconds: float
    text: str  # what the model wrote
    confirmed: Optional[bool] = None  # None: nobody was asked
    extra: dict = field(default_factory=dict)

    def words(self) -> list[str]:
        return [e.words() for e in self.edits]

    def to_dict(self) -> dict:
        return {"guidance": self.guidance, "edits": [e.line() for e in self.edits],
                "words": self.words(), "confirmed": self.confirmed,
                "optimal_length": self.optimal_length, "seconds": round(self.seconds, 3),
                **self.extra}

    def summary(self) -> str:
        return "the guidance means: " + "; ".join(self.words())


def compile_messages(vocabulary: Vocabulary, guidance: str, folder: Path | None = None
                     ) -> tuple[str, str]:
    """(system, user) texts of the compiler's prompt; the system text is the template's first
    line, so it is shared by every problem."""
    kinds = "\n".join(HELP[k] for k in vocabulary.kinds())
    slots = f"SLOTS: {' '.join(vocabulary.slots)}" if vocabulary.slots else ""
    folder = folder if folder is not None and (folder / "compile.txt").is_file() else None
    text = render("compile.txt", folder, kinds=kinds, task=vocabulary.task,
                  robots=" ".join(vocabulary.robots), items=" ".join(vocabulary.items),
                  slots=slots, guidance=" ".join(guidance.split()))
    system, _, user = text.partition("\n")
    return system.strip(), "\n".join(line for line in user.splitlines() if line.strip()) + "\n"


def edit_grammar(vocabulary: Vocabulary, max_edits: int = MAX_EDITS) -> str:
    """GBNF: one to ``max_edits`` edit lines of this problem's kinds over its own names."""
    rules, roles = [], set()
    for kind in vocabulary.kinds():
        arg_roles = KINDS[kind][0]
        roles.update(arg_roles)
        parts = [_literal(kind)] + [f'" " r-{r}' for r in arg_roles]
        rules.append(f"e-{kind.lower()} ::= " + " ".join(parts))
    lines = [f'root ::= edit ("\\n" edit){{0,{max_edits - 1}}} "\\n"',
             "edit ::= " + " | ".join(f"e-{k.lower()}" for k in vocabulary.kinds())]
    lines += rules
    for role in sorted(roles):
        if role == "word":
            lines.append('r-word ::= [a-z] [a-z0-9_-]{0,23}')
        else:
            names = vocabulary.names(role)
            lines.append(f"r-{role} ::= " + (" | ".join(_literal(n) for n in names)
                                             or '"none"'))
    return "\n".join(lines) + "\n"


def write_edits(vocabulary: Vocabulary, guidance: str, llm, *, folder: Path | None = None,
                seed: int = 0) -> tuple[str, int]:
    """(the model's edit lines, completion tokens) for ``guidance``, greedy, under the
    problem's grammar."""
    system, user = compile_messages(vocabulary, guidance, folder)
    prompt = llm.render(system, [user], answer_prefix=ANSWER)
    out = llm.complete(prompt, max_tokens=16 * MAX_EDITS, grammar=edit_grammar(vocabulary),
                       stop=["\n\n"], temperature=0.0, seed=seed)
    return out.text, out.completion_tokens


def compiler_llm(config=None):
    """The compiler's model: the planner config's model with the guidance adapter
    (``config.guidance_adapter``, default the shipped one)."""
    from sgdt.planner.backend import load_llm
    from sgdt.planner.loop import PlannerConfig

    config = config or PlannerConfig()
    require_compiler(config)
    return load_llm(**compiler_llm_settings(config))


def require_compiler(config) -> None:
    """ResourceError (exit 6) when the compiler has no adapter to run with: the embedded
    model without checkpoints/guidance-lora and no --guidance-adapter."""
    from sgdt.errors import ResourceError
    from sgdt.planner.adapter import default_adapter

    chosen = config.guidance_adapter
    if (chosen is None or str(chosen).lower() == "default") and config.model is None \
            and default_adapter(DEFAULT_COMPILER_ADAPTER) is None:
        # the planner's adapter would stand in for it and write plans, not edits
        raise ResourceError(f"no guidance compiler adapter (checkpoints/"
                            f"{DEFAULT_COMPILER_ADAPTER}); train it with "
                            "scripts/retrain/retrain-guidance.sh or pass --guidance-adapter")


def compiler_llm_settings(config) -> dict:
    """The keyword arguments of :func:`sgdt.planner.backend.load_llm` for the compiler's
    model (:func:`compiler_llm`; ``preload_llm`` takes the same)."""
    return dict(model=config.model, n_ctx=2048, seed=config.seed,
                adapter=config.guidance_adapter, default_adapter=DEFAULT_COMPILER_ADAPTER)


def compile_guidance(problem: "Problem", guidance: str, *, llm=None, config=None,
                     reaches: ReachCheck | None = None, confirm: Confirm | None = None,
                     timeout: float = 60.0) -> Compiled:
    """Compile ``guidance`` for ``problem``: the model's edits, applied and checked (see the
    module). ``llm``: any object with ``render`` and ``complete`` (default
    :func:`compiler_llm`); ``reaches``: the reach check of assignments (None: none);
    ``confirm``: asked with the result (``--interactive``); a no is a refusal."""
    start = time.perf_counter()
    edits, text = _model_edits(problem, guidance, llm, config)
    return _checked(problem, guidance, edits, text, start, reaches, confirm, timeout)


def _model_edits(problem: "Problem", guidance: str, llm, config) -> tuple[tuple[Edit, ...], str]:
    """(the edits the model writes for ``guidance``, its text); GuidanceRefused when it
    writes none that parse."""
    if not isinstance(guidance, str) or not guidance.strip():
        raise InputError("the guidance is empty")
    if len(guidance) > MAX_GUIDANCE_CHARS:
        raise InputError(f"the guidance is {len(guidance)} characters long; at most "
                         f"{MAX_GUIDANCE_CHARS} are read")
    vocabulary = Vocabulary.of(problem.spec)
    llm = llm or compiler_llm(config)
    folder = Path(config.prompts) if config is not None and config.prompts else None
    with getattr(llm, "lock", None) or contextlib.nullcontext():
        text, _ = write_edits(vocabulary, guidance, llm, folder=folder,
                              seed=config.seed if config is not None else 0)
    try:
        edits = parse_edits(text, vocabulary, "<compiled guidance>")
    except InputError as exc:  # only a cut-off generation gets past the grammar
        raise GuidanceRefused(f"the guidance could not be compiled ({exc.message})") from None
    if not edits:
        raise GuidanceRefused("the guidance could not be compiled into any edit")
    guessed = unnamed(edits, guidance, vocabulary)
    if guessed:
        edit, arg, role = guessed[0]
        raise GuidanceRefused(f"the guidance does not say which {role}: the compiler wrote "
                              f"'{edit.line()}', and the words name no {arg!r}; name the "
                              f"{role}")
    return edits, text


# a word that names no item on its own, though an item's name has it
_COMMON = {"can", "box", "slice", "the", "and", "bin"}
_SYNONYMS = {"middle": ("middle", "center", "centre", "central", "mid"),
             "back": ("back", "rear")}


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+|[0-9]+", text.lower().replace("_", " "))


def _said(word: str, words: list[str]) -> bool:
    """Whether ``word`` is one of ``words``, allowing a plural and, for words of six letters
    or more, a slip of one letter or two swapped (shorter ones would take each other: slice,
    alice)."""
    for w in words:
        if w == word or w.rstrip("s") == word or w.removesuffix("es") == word \
                or (w.endswith("ies") and w[:-3] + "y" == word):
            return True
        if len(word) >= 6 and difflib.SequenceMatcher(None, w, word).ratio() >= 0.8:
            return True
    return False


def unnamed(edits, guidance: str, vocabulary: Vocabulary) -> list[tuple[Edit, str, str]]:
    """(edit, argument, role) for each argument of the compiled edits that the guidance's
    words do not name: an item by a word of its name that no other item shares, a robot by
    its name, a slot by its row and its column. An argument the words do not name is the
    model's guess ("put it at the back": which slot?), so the compiler refuses rather than
    acts on it."""
    words = _words(guidance)
    shared = Counter(w for item in vocabulary.items for w in set(_words(item)))
    missing = []
    for edit in edits:
        for arg, role in zip(edit.args, KINDS[edit.kind][0]):
            if role == "item":
                own = [w for w in _words(arg) if not w.isdigit()]  # bread_slice1: bread, slice
                ok = any(_said(w, words) for w in own
                         if w not in _COMMON and shared.get(w, 0) == 1) \
                    or ("bread" in own and (_said("bread", words) or _said("slice", words)))
            elif role == "robot":
                ok = _said(arg, words)
            elif role == "slot":
                row, col = arg.split("_")[1:]
                ok = all(any(_said(w, words) for w in _SYNONYMS.get(part, (part,)))
                         for part in (row, col))
            else:  # an UNKNOWN word: refused whatever it says
                ok = True
            if not ok:
                missing.append((edit, arg, role))
    return missing


def _checked(problem: "Problem", words: str, edits: tuple[Edit, ...], text: str, start: float,
             reaches: ReachCheck | None, confirm: Confirm | None, timeout: float) -> Compiled:
    """The edits applied, checked (with earlier guidance's) and, when asked, confirmed."""
    changed = apply(problem, edits, reaches)
    length = check_solvable(changed, timeout, changed.edits)  # earlier guidance's too
    compiled = Compiled(words, tuple(dict.fromkeys(edits)), changed, length,
                        time.perf_counter() - start, text)
    if confirm is not None:
        compiled.confirmed = bool(confirm(compiled))
        if not compiled.confirmed:
            raise GuidanceRefused("the operator did not confirm the guidance: "
                                  + "; ".join(compiled.words()))
    return compiled


def guide(problem: "Problem", guidance: str | None = None, edits: str | None = None, *,
          config=None, reaches: ReachCheck | None = None, confirm: Confirm | None = None,
          llm=None, timeout: float = 60.0) -> Compiled | None:
    """The problem as the operator's ``guidance`` (words, compiled by the LLM) or ``edits``
    (edit lines, as the compiler writes them: no model) changes it, checked; None without
    either. Both may be given: the edits then join the compiled ones."""
    if not guidance and not edits:
        return None
    start = time.perf_counter()
    given = parse_edits(edits, Vocabulary.of(problem.spec), "--edits") if edits else ()
    words, text = guidance or "", ""
    if guidance:  # the model's edits first, then the given ones: applied and checked once
        written, text = _model_edits(problem, guidance, llm, config)
        given = written + given
    return _checked(problem, words, given, text, start, reaches, confirm, timeout)
