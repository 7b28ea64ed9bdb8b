"""The fan-out to the tabs: messages in order and never dropped, frames the latest only and
at most one per frame interval, a tab that falls too far behind marked for a reconnect."""

from __future__ import annotations

import asyncio
import json

from sgdt.console import hub as hubs
from sgdt.console.hub import FRAME_HEADER, Hub


def run(coro):
    return asyncio.new_event_loop().run_until_complete(coro)


def test_frames_are_capped_and_the_latest_messages_all_arrive_in_order():
    async def main():
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        sub = hub.subscribe()
        got: list = []

        async def tab():
            while True:
                got.extend(await sub.next(1 / 15))

        reader = asyncio.create_task(tab())
        for i in range(60):  # 60 frames and 60 messages in one second
            hub._fan_frame(FRAME_HEADER.pack(0.0, i) + b"jpeg")
            hub._fan_message(json.dumps({"i": i}))
            await asyncio.sleep(1 / 60)
        await asyncio.sleep(0.2)
        reader.cancel()
        return got, sub
    got, sub = run(main())
    frames = [FRAME_HEADER.unpack(g[:12])[1] for g in got if isinstance(g, bytes)]
    messages = [json.loads(g)["i"] for g in got if isinstance(g, str)]
    assert messages == list(range(60))
    assert 12 <= len(frames) <= 18, frames  # 15 a second, not 60
    assert frames == sorted(frames) and frames[-1] == 59  # the latest one comes last
    assert sub.frames_dropped == 60 - len(frames)


def test_a_tab_too_far_behind_is_marked_and_a_closed_one_gets_nothing_more(monkeypatch):
    monkeypatch.setattr(hubs, "MAX_QUEUED", 5)

    async def main():
        hub = Hub()
        hub.attach(asyncio.get_running_loop())
        slow = hub.subscribe()
        for i in range(8):
            hub._fan_message(str(i))
        assert slow.overflowed and len(slow.messages) == 5
        slow.closed = True
        return await asyncio.wait_for(slow.next(), 1)
    assert run(main()) == ["0", "1", "2", "3", "4"]


def test_publishing_without_a_loop_or_after_it_closed_is_harmless():
    hub = Hub()
    hub.publish({"type": "state"})  # no server yet
    loop = asyncio.new_event_loop()
    hub.attach(loop)
    loop.close()
    hub.publish_frame(b"x", 0.0, 1)  # the server has gone
