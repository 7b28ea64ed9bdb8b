"""Fan-out from the episode thread to every watching tab, without ever blocking the episode.

Each tab (a WebSocket) is a :class:`Subscriber`: the messages in order (the plan, the
timeline, the state: none is ever dropped) and the latest frame only (a tab that falls behind
skips frames instead of delaying the others, or the episode). The episode thread hands both
to the event loop with ``call_soon_threadsafe``, so it pays the same for one tab as for four.
"""

from __future__ import annotations

import asyncio
import collections
import json
import struct
import time

FRAME_HEADER = struct.Struct("<dI")  # the render's wall-clock time (s), the control step
MAX_QUEUED = 10_000  # messages a tab may fall behind by before it is dropped (it reconnects)


class Subscriber:
    """One watching tab's queue."""

    def __init__(self) -> None:
        self.messages: collections.deque[str] = collections.deque()
        self.frame: bytes | None = None
        self.wake = asyncio.Event()
        self.frames_dropped = 0
        self.overflowed = False
        self.closed = False  # the tab went away
        self.last_frame = float("-inf")
        self._timer = False  # a wake-up is scheduled for a frame that waits its turn

    async def next(self, frame_interval: float = 0.0) -> list[str | bytes]:
        """Wait for something to send: the queued messages, then the latest frame, at most
        one frame per ``frame_interval`` seconds (a newer frame replaces one that waits for
        its turn: a tab costs the machine the same whatever the episode's pace). Empty once
        :attr:`closed`."""
        while True:
            await self.wake.wait()
            self.wake.clear()
            out: list[str | bytes] = list(self.messages)
            self.messages.clear()
            if self.frame is not None:
                due = self.last_frame + frame_interval - time.monotonic()
                if due <= 0:
                    out.append(self.frame)
                    self.frame, self.last_frame = None, time.monotonic()
                elif not self._timer:  # come back for it when it is due
                    self._timer = True
                    asyncio.get_running_loop().call_later(due, self._due)
            if out or self.closed:
                return out

    def _due(self) -> None:
        self._timer = False
        self.wake.set()


class Hub:
    """The subscribers of the console's one episode stream."""

    def __init__(self) -> None:
        self.loop: asyncio.AbstractEventLoop | None = None
        self.subscribers: set[Subscriber] = set()

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop

    def subscribe(self) -> Subscriber:  # on the event loop
        sub = Subscriber()
        self.subscribers.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)

    # -- from any thread ---------------------------------------------------------------------
    def publish(self, message: dict) -> None:
        self._call(self._fan_message, json.dumps(message, default=str))

    def publish_frame(self, jpeg: bytes, rendered: float, step: int) -> None:
        self._call(self._fan_frame, FRAME_HEADER.pack(rendered, step) + jpeg)

    def _call(self, fn, arg) -> None:
        loop = self.loop
        if loop is None or loop.is_closed():
            return  # no server yet (or any more): nobody is watching
        try:
            loop.call_soon_threadsafe(fn, arg)
        except RuntimeError:  # the loop closed between the check and the call
            pass

    # -- on the event loop -------------------------------------------------------------------
    def _fan_message(self, text: str) -> None:
        for sub in list(self.subscribers):
            if len(sub.messages) >= MAX_QUEUED:
                sub.overflowed = True
            else:
                sub.messages.append(text)
            sub.wake.set()

    def _fan_frame(self, data: bytes) -> None:
        for sub in list(self.subscribers):
            if sub.frame is not None:
                sub.frames_dropped += 1
            sub.frame = data
            sub.wake.set()
