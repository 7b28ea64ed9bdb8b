"""Training examples of the guidance compiler: an operator's sentence and the edits it means.

Each sentence is drawn from the templates below, with the problem's own names spoken as an
operator says them (``the soda can``, ``the front left slot``, ``Bob``), one to three
instructions joined into one sentence; sentences that name something the problem does not
have (``the fridge``) are written ``UNKNOWN fridge``. These templates are the training
phrasings only: the held-out paraphrases that measure the compiler are written by hand in
``benchmarks/guidance/paraphrases.toml`` (validation) and ``paraphrases-test.toml`` (test)
and never drawn from here (a test checks that no sentence of one is a sentence of the
other). Around the instructions: what operators add ("please", "could you"), and now and
then two letters swapped in a word that names nothing of the problem.
"""

from __future__ import annotations

import numpy as np

from sgdt.symbolic.guidance import Edit, Vocabulary

# kind -> training phrasings; {i}, {j}: items, {r}: a robot, {s}: a slot
TEMPLATES: dict[str, tuple[str, ...]] = {
    "PLACE": ("Put the {i} in {s}.", "Place the {i} into {s}.", "The {i} goes in {s}.",
              "Pack the {i} in {s}.", "{i} in {s}.", "Put the {i} into the bin at {s}.",
              "The {i} belongs in {s}.", "{s} gets the {i}.", "Store the {i} in {s}."),
    "ASSIGN": ("{r} takes the {i}.", "Let {r} handle the {i}.", "The {i} is for {r}.",
               "{r} should pick the {i}.", "Give the {i} to {r}.", "{r}, take the {i}.",
               "The {i} should go to {r}.", "Have {r} move the {i}.",
               "{r} will handle the {i}."),
    "BEFORE": ("The {i} before the {j}.", "Place the {i} before the {j}.",
               "Do the {i} first, then the {j}.", "The {j} comes after the {i}.",
               "The {i} prior to the {j}.", "Put the {i} down before the {j}.",
               "The {i} and then the {j}.", "Handle the {i} before you handle the {j}.",
               "{i} first, {j} later."),
    "FIRST": ("{r} goes first.", "{r} starts.", "Start with {r}.", "First {r}.",
              "{r} moves first.", "Let {r} go first.", "{r} begins.",
              "The first turn is {r}'s.", "{r} should start.", "Begin with {r}."),
    "OMIT": ("Leave out the {i}.", "No {i}.", "Without the {i}.", "Do not use the {i}.",
             "Skip the {i}.", "Drop the {i} from the order.", "We don't want the {i}.",
             "Leave the {i} on the table."),
    "REPLACE": ("Use the {j} instead of the {i}.", "Replace the {i} with the {j}.",
                "The {j} instead of the {i}.", "Swap the {i} for the {j}.",
                "Put the {j} in place of the {i}.", "Take the {j} rather than the {i}.",
                "Switch the {i} to the {j}.", "Instead of the {i}, use the {j}.",
                "Use {j}, not {i}."),
    "AVOID": ("Do not use {s}.", "Keep {s} empty.", "Nothing in {s}.", "Leave {s} free.",
              "Don't put anything in {s}.", "{s} stays empty.", "Avoid {s}.",
              "No item goes into {s}."),
}
UNKNOWN_TEMPLATES = ("Put the {i} in the {x}.", "{r} takes the {x}.", "Leave out the {x}.",
                     "Use the {x}.", "Move the {i} to the {x}.", "Put the {i} on the {x}.",
                     "Bring the {x}.", "Add the {x}.", "{r} should fetch the {x}.")
UNKNOWN_WORDS = ("fridge", "shelf", "drawer", "basket", "sink", "oven", "plate", "box",
                 "mustard", "salami", "juice", "eggs", "lettuce_leaf", "napkin", "cupboard",
                 "ketchup", "spoon", "cup", "tray", "counter", "window")
# what operators put around an instruction, and the slips of typing
PREFIXES = ("", "", "", "Please ", "Could you ", "OK, ", "Now ", "I'd like this: ")
SUFFIXES = ("", "", "", " please", " thanks", "!", " ok?")
JOINS = (" ", " and ", ", then ", "; ", " Also, ")


def spoken_item(name: str, rng: np.random.Generator) -> str:
    if name == "bread_slice1":
        return str(rng.choice(["bread_slice1", "bread slice1", "first bread slice",
                               "bottom bread"]))
    if name == "bread_slice2":
        return str(rng.choice(["bread_slice2", "bread slice2", "second bread slice",
                               "top bread"]))
    return str(rng.choice([name, name.replace("_", " ")]))


def spoken_slot(name: str, rng: np.random.Generator) -> str:
    row, col = name.split("_")[1:]
    return str(rng.choice([name, f"the {row} {col} slot", f"the {row}-{col} slot",
                           f"{row} {col}"]))


def spoken_robot(name: str, rng: np.random.Generator) -> str:
    return str(rng.choice([name.capitalize(), name]))


def _one(vocabulary: Vocabulary, order: tuple[str, ...], rng: np.random.Generator
         ) -> tuple[str, Edit]:
    """One instruction and its edit."""
    kinds = [k for k in vocabulary.kinds() if k != "UNKNOWN"]
    if rng.random() < 0.1:
        x = str(rng.choice(UNKNOWN_WORDS))
        text = str(rng.choice(UNKNOWN_TEMPLATES)).format(
            i=spoken_item(str(rng.choice(vocabulary.items)), rng), x=x.replace("_", " "),
            r=spoken_robot(str(rng.choice(vocabulary.robots)), rng))
        return text, Edit("UNKNOWN", (x,))
    outside = [x for x in vocabulary.items if x not in order]
    kind = str(rng.choice([k for k in kinds if k != "REPLACE" or outside]))
    items = list(order) if kind in ("BEFORE", "OMIT", "PLACE") else list(vocabulary.items)
    i, j = (str(x) for x in rng.choice(items, 2, replace=False))
    if kind == "REPLACE":
        i, j = str(rng.choice(order)), str(rng.choice(outside))
    r = str(rng.choice(vocabulary.robots))
    s = str(rng.choice(vocabulary.slots)) if vocabulary.slots else ""
    text = str(rng.choice(TEMPLATES[kind])).format(
        i=spoken_item(i, rng), j=spoken_item(j, rng), r=spoken_robot(r, rng),
        s=spoken_slot(s, rng) if s else "")
    args = {"PLACE": (i, s), "ASSIGN": (i, r), "BEFORE": (i, j), "FIRST": (r,), "OMIT": (i,),
            "REPLACE": (i, j), "AVOID": (s,)}[kind]
    return text, Edit(kind, args)


def guidance_example(spec, rng: np.random.Generator) -> tuple[str, tuple[Edit, ...]]:
    """(an operator's sentence, the edits it means) for a problem's spec: one to three
    instructions, each edit different."""
    vocabulary = Vocabulary.of(spec)
    n = int(rng.choice([1, 1, 2, 3]))
    texts, edits = [], []
    while len(edits) < n:
        text, edit = _one(vocabulary, spec.order, rng)
        if edit not in edits:
            texts.append(text)
            edits.append(edit)
    sentence = texts[0]
    for text in texts[1:]:
        join = str(rng.choice(JOINS))
        if join == " ":  # two sentences
            sentence += " " + text
        elif join == " Also, ":
            sentence += join + text[0].lower() + text[1:]
        else:  # one sentence: " and ", ", then ", "; "
            sentence = sentence.rstrip(".") + join + text[0].lower() + text[1:]
    prefix, suffix = str(rng.choice(PREFIXES)), str(rng.choice(SUFFIXES))
    if prefix:
        sentence = prefix + sentence[0].lower() + sentence[1:]
    if suffix:
        sentence = sentence.rstrip(".") + suffix
    if rng.random() < 0.15:
        sentence = _typo(sentence, vocabulary, rng)
    if rng.random() < 0.3:
        sentence = sentence[0].lower() + sentence[1:]
    return sentence, tuple(edits)


def _typo(sentence: str, vocabulary: Vocabulary, rng: np.random.Generator) -> str:
    """Two neighbouring letters swapped in one word that names nothing of the problem."""
    names = {w for n in (*vocabulary.items, *vocabulary.robots, *vocabulary.slots)
             for w in (n, *n.split("_"))}
    words = sentence.split(" ")
    choices = [k for k, w in enumerate(words) if len(w) > 2 and w.isalpha()
               and w.lower() not in names]
    if not choices:
        return sentence
    k = int(rng.choice(choices))
    w, at = words[k], int(rng.integers(len(words[k]) - 1))
    words[k] = w[:at] + w[at + 1] + w[at] + w[at + 2:]
    return " ".join(words)
