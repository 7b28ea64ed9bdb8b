"""The operator's console, measured in a real browser (Debian's chromium, headless, playwright)
against ``sgdt serve`` on a loopback port.

    .venv/bin/python benchmarks/bench_console.py [--seed 10000] [--episodes 3] [--out DIR]
        [--screenshot docs/console.png]

- **frame latency**: from the render (the episode thread's clock, before the JPEG) to the
  frame decoded in the page (the page's clock; one machine, one wall clock), over every frame
  of real-time episodes (pace 10); goal 200 ms or less at the 95th percentile;
- **control round trip**: from the Pause button's click to the page learning that the
  episode thread holds before its next action (the arms still), during real-time episodes;
  goal 100 ms plus one control step (the step under way finishes first);
- **slow-down with 4 tabs**: the episode's execution seconds with 4 tabs watching against
  none, same episodes, at pace 0 (as fast as the 2 cores go: the tabs' decoding competes with
  the episode) and at pace 10 (real time); goal 10 % or less.

Episodes: 8-item sandwiches of seeds ``--seed``.. (held out), planned by Fast Downward (the
planner does not change what is measured; the figures are of the stream and the controls).
Written to DIR/console.json and console.md (default benchmarks/results/console/latest).
``--screenshot``: also a picture of the page mid-episode, after guidance typed and applied
(LLM planner and compiler), for the README.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))
from machine import describe  # noqa: E402
from sgdt.io import atomic_write_text  # noqa: E402
from tests.console.servers import CHROMIUM, CHROMIUM_ARGS, start_server  # noqa: E402


def quantile(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def start(page, seed: int, pace: float, planner: str = "fast-downward-opt") -> None:
    page.select_option("[data-testid=items]", "8")
    page.fill("[data-testid=seed]", str(seed))
    page.select_option("[data-testid=planner]", planner)
    page.fill("[data-testid=pace]", str(pace))
    page.click("[data-testid=start]")


def wait_end(server, timeout: float = 300) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        state = httpx.get(server.base + "/api/state", headers=server.headers()).json()
        if state["state"] in ("finished", "stopped", "failed"):
            return state
        time.sleep(0.2)
    raise TimeoutError("the episode did not end")


def open_tab(browser, server):
    page = browser.new_page(viewport={"width": 1100, "height": 900})
    page.goto(server.url)
    page.wait_for_function("window.__sgdt.messages > 0")
    return page


def latency_and_control(browser, server, seeds: list[int]) -> dict:
    """Real-time episodes, one tab: every frame's latency, and pause round trips."""
    latencies, trips, step_ms = [], [], []
    for seed in seeds:
        page = open_tab(browser, server)
        start(page, seed, 10)
        page.wait_for_function("window.__sgdt.frames > 10", timeout=120_000)
        for _ in range(3):  # pause, measure, resume, let it run on
            trip = page.evaluate("""async () => {
                const seen = window.__sgdt.stateTimes.length;
                const t0 = performance.now();
                document.querySelector('[data-testid=pause]').click();
                while (true) {
                  const s = window.__sgdt.stateTimes.slice(seen).find(x => x[0] === 'paused');
                  if (s) return s[1] - t0;
                  if (performance.now() - t0 > 5000) return null;
                  await new Promise(r => setTimeout(r, 1));
                }}""")
            trips.append(trip)
            page.click("[data-testid=resume]")
            page.wait_for_timeout(1200)
        state = wait_end(server)
        latencies += page.evaluate("window.__sgdt.latencies")
        report = state["report"]
        step_ms.append(1000 * report["execute_seconds"] / max(report["steps"], 1))
        page.close()
    done = [t for t in trips if t is not None]
    return {"frames": len(latencies),
            "latency_ms": {"p50": round(1000 * quantile(latencies, 0.5), 1),
                           "p95": round(1000 * quantile(latencies, 0.95), 1),
                           "max": round(1000 * max(latencies), 1)},
            "pause_round_trip_ms": {"n": len(trips), "answered": len(done),
                                    "p50": round(quantile(done, 0.5), 1),
                                    "max": round(max(done), 1)},
            "control_step_ms": 100.0,
            "wall_ms_per_step_at_pace_10": round(statistics.mean(step_ms), 1)}


def slowdown(browser, server, seeds: list[int], pace: float) -> dict:
    """Execution seconds per episode with no tab and with 4 tabs, same seeds, alternating."""
    runs = {0: [], 4: []}
    for seed in seeds:
        for tabs in (0, 4):
            pages = [open_tab(browser, server) for _ in range(tabs)]
            r = httpx.post(server.base + "/api/episodes", headers=server.headers(),
                           json={"items": 8, "seed": seed, "planner": "fast-downward-opt",
                                 "pace": pace}, timeout=30)
            r.raise_for_status()
            report = wait_end(server)["report"]
            frames = [p.evaluate("window.__sgdt.frames") for p in pages]
            for p in pages:
                p.close()
            runs[tabs].append({"seed": seed, "execute_seconds": report["execute_seconds"],
                               "steps": report["steps"], "frames_per_tab": frames})
    alone = statistics.mean(r["execute_seconds"] for r in runs[0])
    watched = statistics.mean(r["execute_seconds"] for r in runs[4])
    return {"pace": pace, "runs": runs, "alone_s": round(alone, 3),
            "four_tabs_s": round(watched, 3), "slowdown": round(watched / alone - 1, 4)}


def screenshot(browser, server, seed: int, path: Path) -> None:
    """The page mid-episode after guidance was typed, compiled, confirmed and applied."""
    page = open_tab(browser, server)
    start(page, seed, 10, planner="llm")
    page.wait_for_selector("[data-testid=plan] li[data-status=done]", timeout=120_000)
    state = httpx.get(server.base + "/api/state", headers=server.headers()).json()
    picks = [p["subgoal"].split()[2] for p in state["plan"] if p["subgoal"].startswith("PICK")]
    item = [i for i in picks if i in state["recipe"][1:-1]][-1]
    page.fill("[data-testid=guidance-input]", f"Leave out the {item.replace('_', ' ')}.")
    page.click("[data-testid=guidance-send]")
    page.wait_for_selector("[data-testid=compiled][data-state=compiled]", timeout=60_000)
    page.click("[data-testid=guidance-confirm]")
    page.wait_for_function("document.querySelector('[data-testid=timeline]').innerText"
                           ".includes('applied: OMIT')", timeout=60_000)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(path))
    wait_end(server)
    page.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/console/latest")
    parser.add_argument("--screenshot", type=Path)
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    seeds = list(range(args.seed, args.seed + args.episodes))
    server = start_server()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            if args.screenshot:
                screenshot(browser, server, args.seed, args.screenshot)
            result = {"machine": describe(), "seeds": seeds,
                      "command": "python benchmarks/bench_console.py " + " ".join(sys.argv[1:]),
                      "stream": latency_and_control(browser, server, seeds),
                      "slowdown_fast": slowdown(browser, server, seeds, 0),
                      "slowdown_real_time": slowdown(browser, server, seeds, 10)}
            browser.close()
    finally:
        server.stop()
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "console.json", json.dumps(result, indent=2) + "\n")
    s, fast, real = result["stream"], result["slowdown_fast"], result["slowdown_real_time"]
    lines = [
        "# The operator's console, measured in chromium", "",
        f"`{result['command']}`; {result['machine']}; seeds {seeds[0]}-{seeds[-1]} (8-item "
        "sandwiches, Fast Downward's plans).", "",
        "| figure | measured | goal |", "|---|---|---|",
        f"| frame latency, render to decoded in the page (p50 / p95 / max, {s['frames']} "
        f"frames) | {s['latency_ms']['p50']} / {s['latency_ms']['p95']} / "
        f"{s['latency_ms']['max']} ms | p95 200 ms or less |",
        f"| pause click to arms holding (p50 / max of {s['pause_round_trip_ms']['n']}) | "
        f"{s['pause_round_trip_ms']['p50']} / {s['pause_round_trip_ms']['max']} ms | 100 ms "
        f"+ one control step ({s['control_step_ms']:.0f} ms) |",
        f"| slow-down with 4 tabs, pace 0 (as fast as it goes) | {fast['alone_s']} s -> "
        f"{fast['four_tabs_s']} s: {100 * fast['slowdown']:+.1f} % | 10 % or less |",
        f"| slow-down with 4 tabs, pace 10 (real time) | {real['alone_s']} s -> "
        f"{real['four_tabs_s']} s: {100 * real['slowdown']:+.1f} % | 10 % or less |", ""]
    atomic_write_text(args.out / "console.md", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
