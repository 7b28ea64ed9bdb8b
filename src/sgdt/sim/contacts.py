"""What counts as a collision of an arm in the scene, and the record of those seen.

An overlap of an arm link with the other arm, a fixture or an item it does not hold is a
collision; touching within :data:`CONTACT_DEPTH`, and a hand still :func:`leaving` the item it
has just put down, are not.
"""

from __future__ import annotations

import re

import numpy as np

from sgdt.sim.robots import TOOL_LINK

# overlaps up to 1 mm are touching, within PyBullet's contact margin, not a collision
CONTACT_DEPTH = 0.001
# m: until its tool has moved this far, a hand still rests on the item it put down (which may
# still settle against it: a stack pushes its top item back up by a few millimetres)
RELEASE_CLEARANCE = 0.01
# m: a hand rising straight up from the item it let go of is leaving it (the fingers, which do
# not open, can sit inside a wide item's top) until it has risen this far, its fingers' length
RELEASE_RISE = 0.15


def leaving(drift: np.ndarray) -> bool:
    """Whether a hand whose tool has moved by ``drift`` since it let go of an item is still
    leaving that item: within RELEASE_CLEARANCE of where it let go, or rising straight up
    from there (sideways by no more than RELEASE_CLEARANCE) up to RELEASE_RISE. Touching the
    item then is not a collision; pushing down into it or dragging sideways through it is."""
    if float(np.linalg.norm(drift)) <= RELEASE_CLEARANCE:
        return True
    return float(np.hypot(drift[0], drift[1])) <= RELEASE_CLEARANCE and \
        0.0 <= drift[2] <= RELEASE_RISE
HAND_LINK = re.compile(rf"^({TOOL_LINK}|panda_hand|panda_leftfinger|panda_rightfinger|"
                       r"panda_grasptarget)$")


class Contacts:
    """Overlaps of arm links with the other arm, the fixtures and the items an arm does not
    hold, seen every physics substep. A collision is one stretch of consecutive substeps in
    which a pair (arm link, other body) overlaps; its depth is the deepest overlap seen."""

    KINDS = ("arm-arm", "arm-fixture", "arm-item")

    def __init__(self) -> None:
        self.events: list[dict] = []  # one per collision, in the order they began
        self._open: dict[tuple, dict] = {}  # pair -> its event, while it lasts
        self._seen: set[tuple] = set()
        self.step = 0  # the control step under way (the env sets it)
        self.excused = 0  # substeps in which a dropped item touched the still hand that lost it

    def add(self, kind: str, arm: str, link: str, other: str, depth: float) -> None:
        pair = (kind, arm, link, other)
        self._seen.add(pair)
        event = self._open.get(pair)
        if event is None:
            event = {"kind": kind, "arm": arm, "link": link, "other": other, "depth": 0.0,
                     "step": self.step, "substeps": 0}
            self._open[pair] = event
            self.events.append(event)
        event["depth"] = round(max(event["depth"], float(depth)), 4)
        event["substeps"] += 1

    def end_substep(self) -> None:
        for pair in [p for p in self._open if p not in self._seen]:
            del self._open[pair]
        self._seen = set()

    def counts(self) -> dict[str, int]:
        out = {k: 0 for k in self.KINDS}
        for event in self.events:
            out[event["kind"]] += 1
        return out
