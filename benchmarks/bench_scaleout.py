"""Scale-out: the same GCDT evaluation (default: 100 eight-item episodes, the shipped
checkpoint) in one process, on two local processes, on a local Ray instance with 2 CPUs and on
a two-node Ray cluster simulated on this machine (two raylets on loopback, one CPU each);
wall time of each, the speed-up against one process, and whether every report equals the
one-process report episode by episode.

    .venv/bin/python benchmarks/bench_scaleout.py [--episodes 100] [--items 8]
        [--json benchmarks/results/scaleout.json]

Baseline: one process (``sgdt evaluate --workers 1``). Ray's start-up is inside its wall time,
as a user pays it; the one-off start of the cluster is not (``ray start`` runs before).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--items", type=int, default=8)
    parser.add_argument("--seed", type=int, default=10000)
    parser.add_argument("--json", default=None, help="Also write the figures here.")
    args = parser.parse_args()

    from sgdt.eval.table2 import evaluate
    from sgdt.parallel import Backend
    from sgdt.pipeline import default_checkpoint

    ck = [str(default_checkpoint())]

    def timed(backend):
        start = time.perf_counter()
        report = evaluate(ck, "sandwich", args.items, args.episodes, args.seed, backend=backend)
        return time.perf_counter() - start, report

    rows = []
    base_s, base = timed(Backend())
    rows.append(("one process", base_s, base))
    rows.append(("2 local processes", *timed(Backend(workers=2))))
    rows.append(("Ray, local, 2 CPUs", *timed(Backend(kind="ray", workers=2))))

    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        rows.append(("Ray, 2 nodes x 1 CPU", *timed(Backend(kind="ray", address=cluster.address))))
    finally:
        import ray

        ray.shutdown()
        cluster.shutdown()

    episodes = lambda r: r["columns"][0]["episodes"]  # noqa: E731
    print(f"{args.episodes} episodes, sandwich {args.items} items, {platform.machine()}, "
          f"{os.cpu_count()} cores")
    print(f"{'backend':<22} {'wall s':>8} {'speed-up':>9} {'success %':>10} {'same episodes':>14}")
    out = []
    for name, seconds, report in rows:
        same = episodes(report) == episodes(base)
        col = report["columns"][0]
        print(f"{name:<22} {seconds:8.1f} {base_s / seconds:8.2f}x {col['success_rate']:10.1f} "
              f"{'yes' if same else 'NO':>14}")
        out.append({"backend": name, "seconds": round(seconds, 2),
                    "speedup": round(base_s / seconds, 3), "success_rate": col["success_rate"],
                    "same_episodes": same})
    if args.json:
        from sgdt.io import atomic_write_text

        atomic_write_text(args.json, json.dumps(
            {"episodes": args.episodes, "items": args.items, "seed": args.seed,
             "machine": f"{platform.machine()}, {os.cpu_count()} cores",
             "created": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": out}, indent=2) + "\n")


if __name__ == "__main__":
    main()
