"""Training examples of the guidance compiler: an operator's sentence and the edits it means.

Each instruction is drawn from a small phrase grammar per kind of edit (:data:`FRAMES`): a
frame whose ``[a|b|c]`` groups each pick one alternative (``[|please ]`` may add nothing),
so that the training phrasings vary the verb, the word order (active, passive, the item
first or last, a terse ``the milk -> Bob``), the connective of an order (``before``,
``after``, ``until``, ``once``) and the words around a name, rather than repeating a few
fixed sentences. The problem's own names are spoken as an operator says them (``the soda
can``, ``the front left slot``, ``Bob``); one to three instructions make one sentence;
sentences that name something the problem does not have (``the fridge``) are written
``UNKNOWN fridge``. Around the instructions: what operators add ("please", "could you"),
lower case, dropped punctuation, and now and then a slip of typing in a word
that names nothing of the problem.

These are the training phrasings only: the held-out paraphrases that measure the compiler
are written by hand in ``benchmarks/guidance/`` and never drawn from here (a test checks
that no held-out sentence is one these frames draw).
"""

from __future__ import annotations

import itertools
import re
from functools import lru_cache
from pathlib import Path

import numpy as np

from sgdt.errors import InputError
from sgdt.symbolic.guidance import Edit, Vocabulary

# {i}, {j}: items (BEFORE: {i} is placed first; REPLACE: {j} takes {i}'s place); {r}: a
# robot; {s}: a slot. [a|b]: one of the alternatives.
_PUT = "[put|place|pack|set|stow|store|drop|load|pop|stick|leave]"
_GOES = "[goes|belongs|should go|must go|needs to go|has to go|is going|should end up|ends up]"
_IN = "[in|into|at]"
_HANDLE = "[take|handle|pick|pick up|grab|move|carry|do|place|deal with|get|manage]"
_HANDLES = "[takes|handles|picks|picks up|grabs|moves|carries|does|places|deals with|gets]"
_HANDLED = "[handled|picked|picked up|moved|carried|done|placed|taken|grabbed]"
_PLACE = "[place|put|stack|do|add|put down|set down|handle|lay|pack]"
_PLACED = "[placed|put down|in place|down|done|stacked|on|packed|set]"
_EMPTY = "[empty|free|open|clear|unused|vacant]"
_START = "[goes first|starts|begins|moves first|leads|opens|kicks off|acts first|leads off|" \
         "starts things off|makes the first move|takes the first turn|is up first]"
_OMIT = "[leave out|skip|drop|remove|omit|forget|cut|exclude|ditch|hold|forget about]"

FRAMES: dict[str, tuple[str, ...]] = {
    "PLACE": (
        f"{_PUT} the {{i}} {_IN} {{s}}.",
        f"the {{i}} {_GOES} {_IN} {{s}}.",
        "{s} [gets|holds|takes|is for|should hold|will hold|must hold] the {i}.",
        "[I want|I'd like|we need|I need|let's have] the {i} [in|at] {s}.",
        "[make sure|ensure|check that] the {i} [is|ends up|lands|goes] in {s}.",
        "{i} [->|:|to|into|in] {s}",
        "{s}[:| ->| -] {i}",
        "[reserve|keep|save] {s} for the {i}.",
        "the {i}[,|] {s}[ please|].",
        f"[can|could|would] you {_PUT} the {{i}} {_IN} {{s}}?",
        "[the spot|the place|the slot] for the {i} is {s}.",
        "into {s} [with|goes|for] the {i}.",
    ),
    "ASSIGN": (
        f"{{r}} {_HANDLES} the {{i}}.",
        "the {i} [is for|goes to|belongs to|is assigned to|is a job for] {r}.",
        "the {i} is {r}'s [job|task|item|one|to handle]",
        f"[let|have|make] {{r}} {_HANDLE} the {{i}}.",
        f"get {{r}} to {_HANDLE} the {{i}}.",
        f"the {{i}} [should be|must be|is|will be|gets] {_HANDLED} by {{r}}.",
        f"{{r}}[,|] {_HANDLE} the {{i}}.",
        "[assign|give|hand|leave] the {i} to {r}.",
        "{i} [->|:|for|to|by] {r}",
        "[I want|I'd like|we need] {r} [on|to do|to take|to handle] the {i}.",
        "only {r} [touches|should touch|may touch] the {i}.",
        f"only {{r}} {_HANDLES} the {{i}}.",
        f"{{r}} [should|will|must|can|is going to|needs to|has to] {_HANDLE} the {{i}}.",
        "[use|with] {r} [for|on] the {i}.",
        f"{{r}}, you {_HANDLE} the {{i}}.",
    ),
    "BEFORE": (
        "the {i} [before|prior to|ahead of|earlier than] the {j}.",
        f"{_PLACE} the {{i}} [before|prior to|ahead of|earlier than] the {{j}}.",
        f"{_PLACE} the {{i}} [before|prior to] [you|we] {_PLACE} the {{j}}.",
        "the {j} [after|following|later than|comes after|goes after|only after] the {i}.",
        f"{_PLACE} the {{j}} [after|only after|once|when|as soon as] the {{i}} is {_PLACED}.",
        "the {i} [first|comes first|goes first][,|;| and] then the {j}.",
        "[first|start with] the {i}[,|;| and] [then|after that|afterwards|later|next] the {j}.",
        "{i} [then|and then|before|, then|first, then] {j}",
        f"[don't|do not|never] {_PLACE} the {{j}} [until|before] the {{i}} is {_PLACED}.",
        "[hold off on|wait with|hold] the {j} [until|till] the {i} is [down|in place|placed|done].",
        "the {j} [waits for|has to wait for|must wait for|can wait until after] the {i}.",
        "the {i} [must|should|has to|needs to] [come|go|be placed|be done] [before|ahead of] "
        "the {j}.",
        "the {j} [must|should|has to|needs to] [come|go|be placed|be done] after the {i}.",
        "[I want|I'd like] the {i} [before|ahead of] the {j}.",
        "the {i} [goes|goes down|is placed] [earlier|sooner] than the {j}.",
        "[not|never] the {j} before the {i}.",
        "the {j} [must not|should not|cannot|can't|mustn't|may not|shouldn't] [be placed|go|"
        "come|be put|go down|be stacked|be packed] [before|ahead of] the {i}.",
        "the {i} [must not|should not|can't|shouldn't|may not] [come|go|be placed] after the {j}.",
        "[don't|do not|never] [let|have] the {j} [go|come] before the {i}.",
    ),
    "FIRST": (
        f"{{r}} {_START}.",
        "[let|have|make] {r} [go first|start|begin|lead|open|move first|make the first move].",
        "[start|begin|open|lead|kick off] with {r}.",
        "[the first|the opening] [turn|move|step|pick] is {r}'s.",
        "{r} [first|goes first|to start|starts].",
        "[first up|first turn|first move|first|to start]: {r}",
        "{r} [should|must|will|can|gets to] [go first|start|begin|move first|lead].",
        "{r} [goes|moves|acts|starts] [before|ahead of] the other [arm|robot].",
        "[I want|I'd like] {r} to [go first|start|begin|lead].",
        "[the other arm|the other robot] [waits for|goes after|follows] {r}.",
        "{r} [takes|has|gets|makes] the first [turn|move|step].",
        "{r}, you [start|go first|begin|lead|open|take the first turn|make the first move].",
    ),
    "OMIT": (
        f"{_OMIT} the {{i}}.",
        "[no|without|minus|hold the|none of the] {i}[ please| this time|].",
        "[we don't|I don't|we do not] [need|want|use] the {i}[ this time|].",
        "[don't|do not|never] [use|include|add|pack|put in|touch|move|pick] the {i}.",
        "the {i} [is not needed|stays out|stays on the table|is not part of this|is out|"
        "can stay|stays where it is|is left out|isn't needed|is skipped].",
        "[leave|keep] the {i} [on the table|where it is|alone|out].",
        "[make it|do it|finish] without the {i}.",
        "the {i} [should|must|can] [stay on the table|be left out|be skipped|stay out].",
        "[nix|scrap|lose|strike] the {i}.",
        "{i}[:| -| ->] [skip|out|none|omit|leave it]",
    ),
    "REPLACE": (
        "[use|take|put|add|go with|pick|choose] the {j} [instead of|rather than|in place of|"
        "in lieu of] the {i}.",
        "[replace|swap|switch|exchange|trade] the {i} [for|with] the {j}.",
        "substitute the {i} with the {j}.",
        "[swap|switch|change] out the {i} for the {j}.",
        "[swap|substitute|sub|put] the {j} in for the {i}.",
        "the {j} [instead of|rather than|in place of|not] the {i}.",
        "instead of the {i}[,|] [use|take|put|go with] the {j}.",
        "[change|turn|make] the {i} [to|into] the {j}.",
        "[make it|I'd like|we want|give me] the {j}[,| and] not the {i}.",
        "[no|not] {i}[;|,|.] [the|use|take|] {j} instead.",
        "the {j} [takes|gets|goes in] the {i}'s [place|spot|slot].",
        "the {j} [goes|comes|sits] where the {i} [was|goes|would go|should go].",
        "the {i} is out[,|;| and] the {j} is in.",
        "{i} out, {j} in",
        "not the {i} but the {j}.",
        "[use|put] the {j} in the {i}'s [place|spot].",
        "[out with|away with] the {i}[,|;| and] in with the {j}.",
    ),
    "AVOID": (
        f"[keep|leave] {{s}} {_EMPTY}.",
        "[don't|do not|never] [put|place|pack|load|drop] anything [in|into] {s}.",
        "nothing [goes|should go|may go|must go|is going] [in|into] {s}.",
        f"{{s}} [stays|must stay|should stay|should remain|remains|has to stay] {_EMPTY}.",
        "[avoid|skip|don't use|do not use|stay out of|leave alone|keep away from] {s}.",
        "no [items|item|groceries|products] [in|into|go in] {s}.",
        "{s} is [off limits|blocked|out of use|broken|not available|reserved|taken|closed].",
        "[I want|I'd like] {s} [kept |left |]{empty}.".replace("{empty}", _EMPTY),
        "{s}[:| -] [empty|none|nothing|skip]",
        "[don't|do not] use {s} [at all|for anything|this time|].",
    ),
}
# two edits in one instruction, the second referring back to the first's robot or item
# (a subject left out, "it"): (frame, the edits it means, in its placeholders)
PAIR_FRAMES: tuple[tuple[str, tuple[str, ...]], ...] = (
    (f"{{r}} {_START} and {_HANDLES} the {{i}}.", ("FIRST {r}", "ASSIGN {i} {r}")),
    (f"{{r}} {_HANDLES} the {{i}} and [goes first|starts|begins|leads|moves first].",
     ("ASSIGN {i} {r}", "FIRST {r}")),
    (f"{{r}}[,| will|] {_HANDLE} the {{i}} and the {{j}}.", ("ASSIGN {i} {r}", "ASSIGN {j} {r}")),
    ("the {i} and the {j} [are for|go to] {r}.", ("ASSIGN {i} {r}", "ASSIGN {j} {r}")),
    (f"{_PUT} the {{i}} {_IN} {{s}}[,|;| and] [then |]the {{j}} [after it|right after it|"
     "next|after that].", ("PLACE {i} {s}", "BEFORE {i} {j}")),
    ("the {i} [in|into|at] {s}[,|;| and] the {j} [after it|right after it|next].",
     ("PLACE {i} {s}", "BEFORE {i} {j}")),
    ("[take|grab|pick up] the {i} and [put|place] it [in|into|at] {s}.", ("PLACE {i} {s}",)),
)
UNKNOWN_FRAMES = (
    f"{_PUT} the {{i}} [in|into|on] the {{x}}.", "{r} [takes|brings|fetches|gets] the {x}.",
    f"{_OMIT} the {{x}}.", "[use|add|bring|include|grab] the {x}.",
    "[move|take] the {i} to the {x}.", "[put|set] the {i} [on|next to|by] the {x}.",
    "[we need|I want|add some|give me] {x}.", "{r} should [fetch|get|clean] the {x}.",
    "[stack|pack] it on the {x}.", "the {i} goes [in|on] the {x}.",
)
UNKNOWN_WORDS = ("fridge", "shelf", "drawer", "basket", "sink", "oven", "plate", "box",
                 "mustard", "salami", "juice", "eggs", "lettuce_leaf", "napkin", "cupboard",
                 "ketchup", "spoon", "cup", "tray", "counter", "window", "freezer", "bowl",
                 "pantry", "onion", "butter", "knife", "bag", "table_cloth", "mayo", "jam")
# what operators put around an instruction, and how instructions are joined
PREFIXES = ("", "", "", "", "Please ", "Could you ", "Can you ", "OK, ", "Ok so ", "Now ",
            "Um, ", "Hey, ", "I'd like this: ", "For this one, ", "This time, ", "Note: ",
            "Quick change: ", "One thing: ")
SUFFIXES = ("", "", "", "", " please", " thanks", "!", " ok?", ", thank you", " if you can",
            " for me", ", cheers", "?", " this time", " pls")
# (no ", then": between two instructions it would say an order that no edit records)
JOINS = (" ", " and ", "; ", " Also, ", ", and ", ". Oh and ", ", plus ", " also ", ". And ",
         " & ", ": ", " - ")
_GROUP = re.compile(r"\[([^\[\]]*)\]")
# what may come before an instruction without making it another sentence
_LEAD_INS = "|".join(re.escape(w) for w in sorted(
    {p.strip().rstrip(",:").lower() for p in PREFIXES if p.strip()}
    | {"please", "can you", "could you", "would you", "will you", "ok", "so", "and", "also",
       "then", "oh", "i want you to", "make sure to", "go ahead and"}, key=len, reverse=True))


def _tidy(text: str) -> str:
    """Single spaces, none before a comma or a full stop (an empty alternative leaves them)."""
    return " ".join(text.split()).replace(" ,", ",").replace(" .", ".")


def expand(frame: str) -> list[str]:
    """Every phrasing a frame can draw, its ``[a|b]`` groups each taking every alternative."""
    parts = _GROUP.split(frame)  # text, group, text, group, ...
    choices = [[p] if k % 2 == 0 else p.split("|") for k, p in enumerate(parts)]
    return [_tidy("".join(c)) for c in itertools.product(*choices)]


def draw(frame: str, rng: np.random.Generator) -> str:
    """One phrasing of a frame: each group's alternative drawn at random."""
    parts = _GROUP.split(frame)
    return _tidy("".join(p if k % 2 == 0 else str(rng.choice(p.split("|")))
                         for k, p in enumerate(parts)))


def phrasings() -> set[str]:
    """Every training phrasing, placeholders unfilled (what the held-out test compares)."""
    frames = [f for fs in FRAMES.values() for f in fs] + list(UNKNOWN_FRAMES) + \
        [f for f, _ in PAIR_FRAMES]
    return {p for f in frames for p in expand(f)}


def normalized(text: str) -> str:
    """A sentence as the held-out comparison reads it: lower case, single spaces, no closing
    punctuation."""
    return " ".join(text.lower().split()).rstrip(".!?")


@lru_cache(maxsize=None)
def held_out_patterns(paths: tuple[str, ...]) -> tuple[re.Pattern, ...]:
    """A pattern per held-out paraphrase of the TOML files ``paths`` (as
    benchmarks/guidance/ has them): its normalized text with each placeholder matching any
    words, so that it matches the sentence on every problem, also after the words an
    operator leads in with ("would you" and a held-out sentence reads as that sentence)."""
    import tomllib

    patterns = []
    for path in paths:
        try:
            entries = tomllib.loads(Path(path).read_text())["paraphrase"]
            texts = [normalized(e["text"]) for e in entries]
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise InputError(f"not a paraphrase file ({type(exc).__name__}: {exc})",
                             source=str(path)) from None
        for text in texts:
            # each placeholder as any name it may be filled with, spoken any way
            body = re.sub(r"\\\{([a-z]+)\\\}", lambda m: _names(m.group(1)), re.escape(text))
            # also after the words operators lead in with ("would you " + a held-out one)
            patterns.append(re.compile(f"^(?:(?:{_LEAD_INS}) )*" + body + "$"))
    return tuple(patterns)


# how operators say the bread slices, a robot (before its name) and a bin slot (after its
# row and column)
SPOKEN_BREAD = {
    "bread_slice1": ("bread_slice1", "bread slice1", "first bread slice", "bottom bread",
                     "bottom slice", "first slice of bread"),
    "bread_slice2": ("bread_slice2", "bread slice2", "second bread slice", "top bread",
                     "top slice", "second slice of bread"),
}
ROBOT_TITLES = ("robot", "arm")
SLOT_PLACES = ("slot", "spot", "position", "corner", "place", "compartment", "space", "cell")
# words of the spoken names beyond the names' own (never given a typing slip: a name with a
# slip in it is one the compiler may rightly refuse as unnamed)
SPOKEN_WORDS = {w for forms in SPOKEN_BREAD.values() for f in forms for w in f.split()} | \
    set(ROBOT_TITLES) | set(SLOT_PLACES) | {"bin", "front", "back", "left", "right", "middle"}


@lru_cache(maxsize=None)
def _names(placeholder: str) -> str:
    """A regex group of every way a paraphrase's placeholder may be filled: any item, robot
    or slot of the task families, in any spoken form the training sentences use; any words
    for a placeholder of another name."""
    from sgdt.symbolic.problems import (BIN_SLOTS, FOODS, GROCERIES, GROCERY_ROBOTS,
                                        SANDWICH_ROBOTS, UNSEEN_FOODS)

    items = {f for n in (*FOODS, *GROCERIES, *UNSEEN_FOODS)
             for f in (n, n.replace("_", " "))}
    items |= {f for forms in SPOKEN_BREAD.values() for f in forms}
    robots = {f"{w}{r}" for r in (*GROCERY_ROBOTS, *SANDWICH_ROBOTS)
              for w in ("", *(f"{t} " for t in ROBOT_TITLES))}
    forms = {"i": items, "j": items, "r": robots, "s": set(BIN_SLOTS),
             "row": {"front", "back"}, "col": {"left", "middle", "right"}}.get(placeholder)
    if forms is None:
        return "(.+?)"
    return "(?:" + "|".join(re.escape(f) for f in sorted(forms, key=len, reverse=True)) + ")"


def spoken_item(name: str, rng: np.random.Generator) -> str:
    if name in SPOKEN_BREAD:
        return str(rng.choice(list(SPOKEN_BREAD[name])))
    return str(rng.choice([name, name.replace("_", " ")]))


def spoken_slot(name: str, rng: np.random.Generator) -> str:
    row, col = name.split("_")[1:]
    place = str(rng.choice(list(SLOT_PLACES)))
    return str(rng.choice([name, f"the {row} {col} {place}", f"the {row}-{col} {place}",
                           f"{row} {col}", f"{row}-{col}", f"the bin's {row} {col} {place}",
                           f"the {row} {col} of the bin", f"the {row} {col} {place} of the bin",
                           f"bin {row} {col}"]))


def spoken_robot(name: str, rng: np.random.Generator) -> str:
    spoken = name.capitalize()
    return str(rng.choice([spoken, spoken, name, *(f"{t} {spoken}" for t in ROBOT_TITLES)]))


def _one(vocabulary: Vocabulary, order: tuple[str, ...], rng: np.random.Generator,
         exclude: tuple[re.Pattern, ...] = ()) -> tuple[str, tuple[Edit, ...]]:
    """One instruction and its edits, drawn again while it reads as a held-out sentence."""
    for _ in range(10_000):
        text, edits = _draw_one(vocabulary, order, rng)
        if not _reads_held_out(text, exclude):
            return text, edits
    raise InputError("the held-out paraphrases exclude every training phrasing (a held-out "
                     "sentence of placeholders alone?)")


_CLAUSE = re.compile(r"[;,.!?:]| and | then | also | plus | & ")


def _reads_held_out(text: str, exclude: tuple[re.Pattern, ...]) -> bool:
    """Whether an instruction, or a clause of it ("Bob starts" in "Bob starts and takes the
    milk"), reads as a held-out sentence."""
    plain = normalized(text)
    parts = [plain, *(p.strip() for p in _CLAUSE.split(plain))]
    return any(p.match(part) for p in exclude for part in parts if part)


def _pair(vocabulary: Vocabulary, order: tuple[str, ...], rng: np.random.Generator
          ) -> tuple[str, tuple[Edit, ...]] | None:
    """An instruction of :data:`PAIR_FRAMES` (None where the one drawn needs a slot and the
    task has none)."""
    frame, meant = PAIR_FRAMES[int(rng.integers(len(PAIR_FRAMES)))]
    if "{s}" in frame and not vocabulary.slots:
        return None
    i, j = (str(x) for x in rng.choice(list(order), 2, replace=False))
    if not any(m.startswith(("PLACE", "BEFORE")) for m in meant):  # assignments: any item
        i, j = (str(x) for x in rng.choice(list(vocabulary.items), 2, replace=False))
    r = str(rng.choice(vocabulary.robots))
    s = str(rng.choice(vocabulary.slots)) if vocabulary.slots else ""
    text = draw(frame, rng).format(i=spoken_item(i, rng), j=spoken_item(j, rng),
                                   r=spoken_robot(r, rng), s=spoken_slot(s, rng) if s else "")
    edits = []
    for m in meant:
        kind, *args = m.format(i=i, j=j, r=r, s=s).split()
        edits.append(Edit(kind, tuple(args)))
    return text, tuple(edits)


def _draw_one(vocabulary: Vocabulary, order: tuple[str, ...], rng: np.random.Generator
              ) -> tuple[str, tuple[Edit, ...]]:
    kinds = [k for k in vocabulary.kinds() if k != "UNKNOWN"]
    if rng.random() < 0.12:
        pair = _pair(vocabulary, order, rng)
        if pair is not None:
            return pair
    r = str(rng.choice(vocabulary.robots))
    if rng.random() < 0.1:
        x = str(rng.choice(UNKNOWN_WORDS))
        text = draw(str(rng.choice(UNKNOWN_FRAMES)), rng).format(
            i=spoken_item(str(rng.choice(vocabulary.items)), rng), x=x.replace("_", " "),
            r=spoken_robot(r, rng))
        return text, (Edit("UNKNOWN", (x,)),)
    outside = [x for x in vocabulary.items if x not in order]
    kind = str(rng.choice([k for k in kinds if k != "REPLACE" or outside]))
    items = list(order) if kind in ("BEFORE", "OMIT", "PLACE") else list(vocabulary.items)
    i, j = (str(x) for x in rng.choice(items, 2, replace=False))
    if kind == "REPLACE":
        i, j = str(rng.choice(order)), str(rng.choice(outside))
    s = str(rng.choice(vocabulary.slots)) if vocabulary.slots else ""
    text = draw(str(rng.choice(FRAMES[kind])), rng).format(
        i=spoken_item(i, rng), j=spoken_item(j, rng), r=spoken_robot(r, rng),
        s=spoken_slot(s, rng) if s else "")
    args = {"PLACE": (i, s), "ASSIGN": (i, r), "BEFORE": (i, j), "FIRST": (r,), "OMIT": (i,),
            "REPLACE": (i, j), "AVOID": (s,)}[kind]
    return text, (Edit(kind, args),)


def guidance_example(spec, rng: np.random.Generator, exclude: tuple[re.Pattern, ...] = ()
                     ) -> tuple[str, tuple[Edit, ...]]:
    """(an operator's sentence, the edits it means) for a problem's spec: one to three
    instructions, in the order the sentence says them, no two naming the same item or slot
    and one arm first at most (so that none contradicts another: leave out the tomato and
    replace it). No instruction
    and no sentence reads as a pattern of ``exclude`` (:func:`held_out_patterns`)."""
    vocabulary = Vocabulary.of(spec)
    n = int(rng.choice([1, 1, 2, 3]))
    texts, edits = [], []
    while len(edits) < n:
        text, more = _one(vocabulary, spec.order, rng, exclude)
        named = {a for e in edits for a in e.args if a not in vocabulary.robots}
        new = {a for e in more for a in e.args}
        firsts = sum(e.kind == "FIRST" for e in (*edits, *more))  # one arm goes first
        if not set(more) & set(edits) and not named & new and len(edits) + len(more) <= 4 \
                and firsts <= 1:
            texts.append(text[0].upper() + text[1:] if rng.random() < 0.6 else text)
            edits.extend(more)
    sentence = texts[0]
    for text in texts[1:]:
        join = str(rng.choice(JOINS))
        if join == " ":  # two sentences
            sentence += " " + text
        elif join == " Also, ":  # a second sentence
            sentence = sentence.rstrip(".?") + "." + join + text[0].lower() + text[1:]
        else:  # one sentence, or a second one that goes on from the first
            sentence = sentence.rstrip(".?") + join + text[0].lower() + text[1:]
    prefix, suffix = str(rng.choice(PREFIXES)), str(rng.choice(SUFFIXES))
    if prefix:
        sentence = prefix + sentence[0].lower() + sentence[1:]
    if suffix:
        sentence = sentence.rstrip(".?") + suffix
    if rng.random() < 0.2:
        sentence = _typo(sentence, vocabulary, rng)
    if rng.random() < 0.2:
        sentence = sentence.rstrip(".!?")
    if rng.random() < 0.3:
        sentence = sentence[0].lower() + sentence[1:]
    if _reads_held_out(sentence, exclude):  # the whole, or a clause, reads as one: again
        return guidance_example(spec, rng, exclude)
    return sentence, tuple(edits)


def _typo(sentence: str, vocabulary: Vocabulary, rng: np.random.Generator) -> str:
    """A slip of typing (two neighbouring letters swapped, one left out or doubled) in one
    word that names nothing of the problem."""
    names = {w for n in (*vocabulary.items, *vocabulary.robots, *vocabulary.slots)
             for w in (n, *n.split("_"))} | SPOKEN_WORDS
    words = sentence.split(" ")
    choices = [k for k, w in enumerate(words) if len(w) > 3 and w.isalpha()
               and w.lower() not in names]
    if not choices:
        return sentence
    k = int(rng.choice(choices))
    w, at = words[k], int(rng.integers(len(words[k]) - 1))
    slip = str(rng.choice(["swap", "drop", "double"]))
    words[k] = {"swap": w[:at] + w[at + 1] + w[at] + w[at + 2:], "drop": w[:at] + w[at + 1:],
                "double": w[:at] + w[at] + w[at:]}[slip]
    return " ".join(words)
