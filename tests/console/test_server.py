"""The console's server over real HTTP and WebSockets: its token, origin check, limits and
statuses, and real episodes (Fast Downward's plan, the shipped GCDT, PyBullet) streamed to
several clients, crashing, and stopped by Ctrl-C."""

from __future__ import annotations

import json
import signal
import time

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from tests.console.servers import start_server

pytestmark = pytest.mark.sim

FD = {"task": "sandwich", "items": 5, "seed": 10001, "planner": "fast-downward-opt",
      "pace": 0}


def ws_url(server, token=None) -> str:
    return (server.base.replace("http://", "ws://") + "/api/stream?token="
            + (server.token if token is None else token))


def stream(server, **kw):
    return connect(ws_url(server, kw.pop("token", None)),
                   origin=kw.pop("origin", server.base), open_timeout=10, **kw)


def read_until(ws, predicate, timeout: float = 120):
    """Messages (dicts) and frames (bytes) from ``ws`` until ``predicate(message)``."""
    seen, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        raw = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        item = raw if isinstance(raw, bytes) else json.loads(raw)
        seen.append(item)
        if predicate(item):
            return seen
    raise AssertionError(f"not seen in {timeout} s; last: {seen[-3:]}")


def ended(item) -> bool:
    return isinstance(item, dict) and item.get("type") == "state" and item["state"] in (
        "finished", "stopped", "failed")


def test_every_route_and_the_stream_need_the_token(module_server):
    srv = module_server
    for path in ("/", "/api/state", "/api/episode.gif", "/favicon.ico", "/nowhere"):
        for headers in ({}, {"X-Sgdt-Token": "wrong"}, {"X-Sgdt-Token": srv.token[:-1]}):
            r = httpx.get(srv.base + path, headers=headers)
            assert (r.status_code, r.content) == (403, b""), (path, headers)
    r = httpx.post(srv.base + "/api/episodes", json=FD)
    assert (r.status_code, r.content) == (403, b"")
    r = httpx.get(srv.base + "/?token=" + srv.token)
    assert r.status_code == 200 and "sgdt console" in r.text and "new WebSocket" in r.text
    assert httpx.get(srv.base + "/api/state", headers=srv.headers()).json()["type"] == \
        "snapshot"
    for token in ("", "wrong", srv.token + "x", "é"):
        with pytest.raises(InvalidStatus) as refused:
            stream(srv, token=token)
        assert refused.value.response.status_code == 403


def test_the_stream_refuses_another_origin(module_server):
    srv = module_server
    for origin in ("http://evil.example", srv.base.replace("127.0.0.1", "localhost") + "0",
                   None):
        with pytest.raises(InvalidStatus) as refused:
            connect(ws_url(srv), origin=origin, open_timeout=10)
        assert refused.value.response.status_code == 403
    with stream(srv) as ws:
        assert json.loads(ws.recv(timeout=10))["type"] == "snapshot"


def test_bad_requests_are_named_with_their_status(module_server):
    srv, h = module_server, module_server.headers()

    def post(path, body, **kw):
        return httpx.post(srv.base + path, headers=h, timeout=30, **(
            {"content": body} if isinstance(body, (bytes, str)) else {"json": body}), **kw)

    r = post("/api/episodes", b"x" * 20_000)
    assert r.status_code == 413
    r = httpx.post(srv.base + "/api/episodes", headers=h,  # chunked: no length said
                   content=(b"x" * 4096 for _ in range(8)))
    assert r.status_code == 413 and "16384" in r.json()["error"]
    r = post("/api/episodes", {"disturb": "earthquake"})
    assert r.status_code == 400 and "earthquake" in r.json()["error"]
    r = post("/api/episodes", "{not json")
    assert r.status_code == 400 and "not JSON" in r.json()["error"]
    r = post("/api/episodes", [1, 2])
    assert r.status_code == 400 and "JSON object" in r.json()["error"]
    r = post("/api/episodes", {"task": "sandwich", "speed": 3})
    assert r.status_code == 400 and "'speed'" in r.json()["error"]
    r = post("/api/episodes", {"task": "omelette"})
    assert r.status_code == 400 and "omelette" in r.json()["error"]
    r = post("/api/episodes", {"items": 7})
    assert r.status_code == 400 and "5, 6 or 8" in r.json()["error"]
    r = post("/api/episodes", {"seed": "ten"})
    assert r.status_code == 400 and "'seed'" in r.json()["error"]
    r = post("/api/episodes", {"checkpoint": "/nowhere/at/all"})
    assert r.status_code == 503 and "/nowhere/at/all" in r.json()["error"]
    r = post("/api/control", {"action": "pause"})
    assert r.status_code == 409 and "no episode is running" in r.json()["error"]
    r = post("/api/control", {"action": "explode"})
    assert r.status_code == 400 and "explode" in r.json()["error"]
    r = post("/api/guidance", {"text": "   "})
    assert r.status_code == 422 and "empty" in r.json()["error"]
    r = post("/api/guidance", {"text": "leave out the ham " * 30})
    assert r.status_code == 422 and "at most 400" in r.json()["error"]
    r = post("/api/guidance", {"text": "leave out the ham"})
    assert r.status_code == 409
    r = post("/api/guidance/7", {"confirm": True})
    assert r.status_code == 404
    r = post("/api/guidance/7", {"confirm": "yes"})
    assert r.status_code == 400 and "'confirm'" in r.json()["error"]
    r = httpx.get(srv.base + "/api/nowhere", headers=h)
    assert r.status_code == 404 and "/api/nowhere" in r.json()["error"]


def test_an_episode_streams_to_two_clients_and_one_at_a_time(server):
    srv, h = server, server.headers()
    with stream(srv) as first, stream(srv) as second:
        assert json.loads(first.recv(timeout=10))["state"] == "idle"
        json.loads(second.recv(timeout=10))
        r = httpx.post(srv.base + "/api/episodes", headers=h, json=FD)
        assert r.status_code == 200, r.text
        again = httpx.post(srv.base + "/api/episodes", headers=h, json=FD)
        assert again.status_code == 409 and "stop it" in again.json()["error"]
        seen = read_until(first, ended)
        seen2 = read_until(second, ended)
    for items in (seen, seen2):
        frames = [f for f in items if isinstance(f, bytes)]
        assert len(frames) > 10
        assert frames[-1][12:14] == b"\xff\xd8"  # a JPEG after the 12-byte header
        plans = [m["plan"] for m in items if isinstance(m, dict) and m["type"] == "plan"]
        assert plans and all(p["status"] == "done" for p in plans[-1])
        assert any(m.get("type") == "report" and m["report"]["success"] for m in items
                   if isinstance(m, dict))
    state = httpx.get(srv.base + "/api/state", headers=h).json()
    assert state["state"] == "finished" and state["report"]["success"]
    # pace 0 renders a frame per step, as fast as the machine goes; each tab gets at most 15
    # a second (the server's default cap), the latest ones
    seconds, steps = state["report"]["execute_seconds"], state["report"]["steps"]
    for items in (seen, seen2):
        frames = [f for f in items if isinstance(f, bytes)]
        assert len(frames) <= 15 * seconds + 3, (len(frames), seconds, steps)
    assert state["timeline"][-1]["kind"] == "plan" and state["gif"]
    gif = httpx.get(srv.base + "/api/episode.gif", headers=h, timeout=60)
    assert gif.status_code == 200 and gif.content[:6] == b"GIF89a"
    # a client that goes away mid-episode does not disturb it
    r = httpx.post(srv.base + "/api/episodes", headers=h, json={**FD, "pace": 40})
    assert r.status_code == 200
    with stream(srv) as gone:
        read_until(gone, lambda m: isinstance(m, bytes))
    with stream(srv) as watcher:
        read_until(watcher, ended)
    assert httpx.get(srv.base + "/api/state", headers=h).json()["report"]["success"]


def test_a_crashed_episode_is_shown_and_the_server_goes_on(server, tmp_path):
    srv, h = server, server.headers()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "model.safetensors").write_bytes(b"not a checkpoint at all")
    r = httpx.post(srv.base + "/api/episodes", headers=h,
                   json={**FD, "checkpoint": str(broken)})
    assert r.status_code == 200
    with stream(srv) as ws:
        seen = read_until(ws, ended)
    failed = seen[-1]
    assert failed["state"] == "failed" and "broken" in failed["error"]
    assert "Traceback" not in failed["error"]
    r = httpx.post(srv.base + "/api/episodes", headers=h, json=FD)
    assert r.status_code == 200
    with stream(srv) as ws:
        assert read_until(ws, ended)[-1]["state"] == "finished"


def test_ctrl_c_stops_the_episode_and_the_server_cleanly():
    srv = start_server()
    try:
        r = httpx.post(srv.base + "/api/episodes", headers=srv.headers(),
                       json={**FD, "pace": 5})
        assert r.status_code == 200
        with stream(srv) as ws:
            read_until(ws, lambda m: isinstance(m, bytes))
            started = time.monotonic()
            code = srv.stop(signal.SIGINT)
        assert code == 0, srv.proc.stderr.read().decode()
        assert time.monotonic() - started < 15
        assert "the episode was stopped at step" in srv.proc.stdout.read().decode()
        assert "Traceback" not in srv.proc.stderr.read().decode()
    finally:
        srv.stop(signal.SIGKILL)


def test_a_port_in_use_and_an_open_host_are_said():
    from conftest import run_sgdt

    srv = start_server()
    try:
        port = srv.base.rsplit(":", 1)[1]
        taken = run_sgdt("serve", "--port", port, "--no-preload", timeout=60)
        assert taken.returncode == 6 and f"cannot listen on 127.0.0.1:{port}" in taken.stderr
        assert "--port" in taken.stderr
    finally:
        srv.stop()
    bad = run_sgdt("serve", "--host", "no.such.host.invalid", "--no-preload", timeout=60)
    assert bad.returncode == 2 and "no.such.host.invalid" in bad.stderr
    for flag, value, said in (("--max-guidance", "900", "at most 500"),
                              ("--max-fps", "0", "max_fps must be above 0"),
                              ("--max-body", "0", "max_body must be a whole number above 0")):
        bad = run_sgdt("serve", flag, value, "--no-preload", timeout=60)
        assert bad.returncode == 2 and said in bad.stderr, bad.stderr
    wide = start_server("--host", "0.0.0.0")
    try:
        assert httpx.get(wide.base + "/api/state", headers=wide.headers()).status_code == 200
    finally:
        wide.stop()
    assert "reachable from the network" in wide.proc.stderr.read().decode()


def test_a_tab_opened_mid_episode_shows_each_timeline_entry_once(server):
    srv, h = server, server.headers()
    r = httpx.post(srv.base + "/api/episodes", headers=h,
                   json={**FD, "pace": 30, "disturb": "knock"})
    assert r.status_code == 200
    with stream(srv) as early:
        read_until(early, lambda m: isinstance(m, dict) and m.get("type") == "timeline")
        with stream(srv) as late:  # opens with a snapshot, then the stream
            seen = read_until(late, ended)
        early_seen = read_until(early, ended)
    snapshot = seen[0]
    assert snapshot["type"] == "snapshot" and snapshot["timeline"]
    entries = snapshot["timeline"] + [m["entry"] for m in seen[1:] if isinstance(m, dict)
                                      and m["type"] == "timeline"]
    shown = {e["n"]: e for e in entries}  # the page keeps each number once
    final = httpx.get(srv.base + "/api/state", headers=h).json()["timeline"]
    assert [shown[n] for n in sorted(shown)] == final
    assert any(e["kind"] == "disturbance" for e in final)
    assert all(m["episode"] == snapshot["episode"] for m in seen + early_seen
               if isinstance(m, dict))


@pytest.mark.llm
def test_guidance_and_controls_over_http_with_the_real_compiler(server):
    srv, h = server, server.headers()

    def post(path, body):
        return httpx.post(srv.base + path, headers=h, json=body, timeout=120)

    assert post("/api/episodes", {**FD, "pace": 10}).status_code == 200
    with stream(srv) as ws:
        read_until(ws, lambda m: isinstance(m, dict) and m.get("state") == "running")
        state = httpx.get(srv.base + "/api/state", headers=h).json()
        item = [p["subgoal"].split()[2] for p in state["plan"]
                if p["subgoal"].startswith("PICK")
                and p["subgoal"].split()[2] in state["recipe"][1:-1]][-1]
        # paused while the guidance is compiled: under load a compile can outlast the
        # episode's few seconds of steps
        assert post("/api/control", {"action": "pause"}).status_code == 200
        read_until(ws, lambda m: isinstance(m, dict) and m.get("state") == "paused")
        first = post("/api/guidance", {"text": f"Leave out the {item}."}).json()
        assert first["edits"] == [f"OMIT {item}"] and item in first["summary"]
        assert post(f"/api/guidance/{first['id']}", {"confirm": False}).json() == {
            "cancelled": True}
        assert post(f"/api/guidance/{first['id']}", {"confirm": True}).status_code == 404
        fridge = post("/api/guidance", {"text": "put the ham in the fridge"}).json()
        assert "refused" in fridge and "fridge" in fridge["refused"]
        again = post("/api/guidance", {"text": f"Leave out the {item}."}).json()
        assert post(f"/api/guidance/{again['id']}", {"confirm": True}).json() == {
            "confirmed": True}
        assert post("/api/disturb", {"kind": "move"}).json() == {"queued": "move"}
        assert post("/api/control", {"action": "resume"}).status_code == 200
        read_until(ws, ended, timeout=180)
    final = httpx.get(srv.base + "/api/state", headers=h).json()
    kinds = [e["kind"] for e in final["timeline"]]
    assert kinds.index("guidance-cancelled") < kinds.index("guidance-confirmed") < \
        kinds.index("monitor-guidance")
    assert [e for e in final["timeline"] if e["kind"] == "disturbance"
            and e["disturbance"] == "move"]
    applied = [e for e in final["timeline"] if e["kind"] == "monitor-guidance"]
    assert applied[0]["edits"] == [f"OMIT {item}"], applied
    assert [e["kind"] for e in final["timeline"]].count("guidance-refused") == 1
    assert final["report"]["success"], final["report"]
    assert not [p for p in final["plan"] if p["subgoal"].startswith("PUT ")
                and p["subgoal"].split()[2] == item]
    late = post(f"/api/guidance/{again['id']}", {"confirm": True})
    assert late.status_code == 404
    assert post("/api/guidance", {"text": "leave out the ham"}).status_code == 409
