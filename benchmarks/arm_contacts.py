"""Where the arms' links overlap other things during expert episodes (issue 12, before any
collision rule): every physics substep, PyBullet's closest-point query of each arm against the
other arm, the fixtures (table, board, bin and its walls) and the items it does not hold.

    .venv/bin/python benchmarks/arm_contacts.py [--episodes 10]

The arms are kinematic and their collision filters are off, so nothing is pushed: this only
looks. The tool resting on the item of its own PICK or PUT is a grasp, not a contact, and is
not counted. Writes benchmarks/results/arm-contacts.json.
"""

from __future__ import annotations

import argparse
import collections
import json
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def watch(env, tally: dict) -> None:
    """Count this substep's overlaps into ``tally[(kind, arm, other, link name)]``."""
    scene = env.scene
    c = scene.client
    names = list(scene.arms)
    sg = env.subgoal
    for i, name in enumerate(names):
        arm = scene.arms[name]
        held = scene.holding(name)
        others = [("arm-arm", names[1], scene.arms[names[1]].body)] if i == 0 else []
        others += [("arm-fixture", n, b) for n, b in scene.statics.items()]
        others += [("arm-item", n, b) for n, b in scene.bodies.items() if n != held]
        for kind, other, body in others:
            for point in c.getClosestPoints(arm.body, body, 0.0):
                link = point[3]
                if kind == "arm-item" and link == arm.tool and sg.robot == name \
                        and other == sg.obj:
                    continue  # the tool on the item it picks or puts
                key = (kind, name, other, c.getJointInfo(arm.body, link)[12].decode()
                       if link >= 0 else "base")
                depth = -point[8]
                count, deepest = tally.get(key, (0, 0.0))
                tally[key] = (count + 1, max(deepest, depth))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/arm-contacts.json")
    args = parser.parse_args()

    from sgdt.sim import scene as scene_module
    from sgdt.sim.env import CollabEnv
    from sgdt.sim.expert import run_episode

    current: dict = {}
    built = scene_module.Scene.__init__

    def init(self, *a, **k):  # every scene an episode builds: its substeps are watched
        built(self, *a, **k)
        raw = self.client.stepSimulation

        def stepped():
            raw()
            if "env" in current and current["env"].scene is self:
                watch(current["env"], current["tally"])

        self.client.stepSimulation = stepped

    scene_module.Scene.__init__ = init
    rows = []
    for task, items in (("sandwich", 5), ("sandwich", 6), ("sandwich", 8), ("grocery", 6)):
        env = CollabEnv(task=task, items=items)
        per_episode = []
        start = time.perf_counter()
        for seed in range(10_000, 10_000 + args.episodes):
            tally: dict = {}
            current.update(env=env, tally=tally)
            report = run_episode(env, seed=seed)
            per_episode.append((report["success"], tally))
        seconds = time.perf_counter() - start
        env.close()
        kinds = collections.Counter()
        deepest = collections.defaultdict(float)
        deepest_link: dict = {}
        links = collections.Counter()
        for _, tally in per_episode:
            for kind in {k[0] for k in tally}:
                kinds[kind] += 1
            for (kind, arm, other, link), (n, depth) in tally.items():
                deepest[kind] = max(deepest[kind], depth)
                where = f"{kind}: {arm}.{link} / {other}"
                links[where] += n
                deepest_link[where] = round(max(deepest_link.get(where, 0.0), depth), 4)
        rows.append({"task": f"{task}-{items}", "episodes": args.episodes,
                     "physical_success": sum(s for s, _ in per_episode),
                     "episodes_with_contact": dict(kinds),
                     "deepest_m": {k: round(v, 4) for k, v in deepest.items()},
                     "deepest_m_by_link": deepest_link,
                     "substeps_in_contact_by_link": dict(links.most_common()),
                     "seconds": round(seconds, 1)})
        print(f"{task}-{items}: episodes with contact {dict(kinds)}, deepest "
              f"{ {k: round(v, 3) for k, v in deepest.items()} } m")
    from sgdt.io import atomic_write_text

    atomic_write_text(args.out, json.dumps({"held_out_seeds_from": 10_000,
                                            "machine": platform.machine(),
                                            "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
