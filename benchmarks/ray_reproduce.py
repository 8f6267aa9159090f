"""Wall time of `safediff reproduce --quick` on this machine: cell after cell in one process,
against every missing cell as a Ray task on a local Ray with two workers.

Both runs compute with one torch thread per process (so two Ray tasks fit two cores, and the
numbers of both runs are the same, which is checked), into fresh folders, with the shipped
models. Printed: both wall times, their ratio, and Ray's overhead per cell against a perfect
split of the local time over the workers. Ray's start is timed apart.

    python benchmarks/ray_reproduce.py [--robots point_mass] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from safediff import paths
from safediff.reproduce import cluster
from safediff.planning import PlannerConfig
from safediff.reproduce.config import REPRODUCE_PRESETS
from safediff.reproduce.driver import reproduce, requests


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", default=["point_mass"])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = replace(
        REPRODUCE_PRESETS["quick"],
        robots=tuple(args.robots),
        sweep_robots=(),
        safety_methods=(),
        selections=(),
        videos=False,
    )
    cells = len({json.dumps(vars(r), sort_keys=True, default=str) for r in requests(config)})
    checkpoints = paths.checkpoint_root(None)
    with tempfile.TemporaryDirectory() as folder:
        local, remote = Path(folder) / "local", Path(folder) / "ray"
        start = time.perf_counter()
        reproduce(config, local, checkpoints, PlannerConfig(), progress=False)
        local_seconds = time.perf_counter() - start
        import ray

        start = time.perf_counter()
        ray.init(num_cpus=args.workers, include_dashboard=False, logging_level="ERROR", log_to_driver=False)
        start_seconds = time.perf_counter() - start
        start = time.perf_counter()
        reproduce(config, remote, checkpoints, PlannerConfig(), progress=False, ray=cluster.LOCAL)
        ray_seconds = time.perf_counter() - start
        ray.shutdown()
        same = all(
            {k: v for k, v in json.loads(p.read_text()).items() if k != "latency_ms"}
            == {k: v for k, v in json.loads((remote / "runs" / p.name).read_text()).items() if k != "latency_ms"}
            for p in (local / "runs").glob("*.json")
        )
    print(
        f"reproduce --quick, robots {' '.join(args.robots)}, Table III and Fig. 2: {cells} cells, 1 torch thread each"
    )
    print(f"local, one process:          {local_seconds:7.1f} s")
    print(f"Ray, {args.workers} workers:               {ray_seconds:7.1f} s  (Ray's start: {start_seconds:.1f} s more)")
    print(f"speed-up local / Ray:        {local_seconds / ray_seconds:7.2f}x  (perfect: {args.workers}x)")
    overhead = (ray_seconds - local_seconds / args.workers) / cells
    print(f"overhead per cell:           {overhead:7.2f} s  (against the local time split evenly over the workers)")
    print(f"cells equal to the local run's (all but wall times): {same}")


if __name__ == "__main__":
    main()
