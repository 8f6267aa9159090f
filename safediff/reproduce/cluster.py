"""Ray for sweeps: evaluations and reproduce cells as Ray tasks, on this machine or a cluster.

Ray is optional (`pip install "safediff[ray]"`). The driver (the process that runs `safediff`)
loads and checks everything, sends each model once through Ray's object store, and writes
every file itself as each task returns, so workers need neither the checkpoints nor the output
folder, only safediff installed.

Results are those of a local run, number for number. Episode e of an evaluation has seed
`seed + e` for its layout and for its planner's noise (`safediff.evaluation.episodes`), whichever
process, chunk or batch it is planned in; and every task computes with as many torch threads
as the driver does (and asks Ray for as many CPUs), because torch's gradients on the CPU
differ in their last bits between thread counts (measured: the value model's guidance
gradient, 1.5e-8 between 1 and 2 threads), which a closed loop can grow into another outcome.
With the default of one thread per process (`safediff.threads`), a task runs on each core.

A task whose worker dies (killed, out of memory, its node lost) runs again on another worker, up
to `RETRIES` times, and gives the same result there, so a sweep still ends complete; a task that
raises (our ValueErrors: bad settings) is not run again, since it would raise again.
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable, Iterator, Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from tqdm import tqdm

if TYPE_CHECKING:
    from safediff.models.checkpoint import Models

INSTALL = 'pip install "safediff[ray]"'
LOCAL = "local"  # the address that starts (or joins) a Ray on this machine
RETRIES = 3  # runs again of a task whose worker died


def require_ray() -> ModuleType:
    try:
        import ray
    except ImportError:
        raise ValueError(f"--ray needs Ray, which is not installed; install it with {INSTALL}") from None
    return ray


@contextlib.contextmanager
def session(address: str = LOCAL) -> Iterator[ModuleType]:
    """Ray connected to `address` ('local': a Ray on this machine, started if none runs); shut down
    again at the end if this call connected it."""
    ray = require_ray()
    if ray.is_initialized():  # connected by the caller (a script, a test): used as it is
        connected = ray.get_runtime_context().gcs_address
        if address not in (LOCAL, connected):
            raise ValueError(f"this process is already connected to the Ray cluster at {connected!r}, not {address!r}")
        yield ray
        return
    options = {"logging_level": "ERROR", "log_to_driver": False}
    try:
        if address == LOCAL:
            ray.init(include_dashboard=False, **options)
        else:
            _check_reachable(address)  # Ray itself retries an unreachable address for minutes
            ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError) as error:
        raise ValueError(
            f"cannot connect to the Ray cluster at {address!r} ({error}); give the head node's address as HOST:PORT "
            "(what `ray start --head` printed), or --ray alone for a Ray on this machine"
        ) from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _check_reachable(address: str, seconds: float = 5.0) -> None:
    host, colon, port = address.removeprefix("ray://").rpartition(":")
    if not colon or not host or not port.isdigit():
        raise ValueError("it is not HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=seconds).close()
    except OSError as error:
        raise ConnectionError(f"nothing answers there within {seconds:g} s: {error}") from None


def run_tasks(
    function: Callable,
    jobs: Sequence[tuple],
    address: str = LOCAL,
    description: str = "ray tasks",
    progress: bool = True,
) -> Iterator[tuple[int, Any]]:
    """`function(*job)` for every job as a Ray task with this process's torch threads; yields
    (job index, result) as each finishes, so the caller can write it at once. Models among the
    arguments go to the object store once, however many jobs share them. A task whose worker
    dies runs again (`RETRIES`); one that raises does not."""
    import torch  # here, as Ray is: the command line's --help reads this module's constants

    from safediff.models.checkpoint import Models

    threads = torch.get_num_threads()
    with session(address) as ray:
        largest = max((node["Resources"].get("CPU", 0) for node in ray.nodes() if node["Alive"]), default=0)
        if largest < threads:
            raise ValueError(
                f"the tasks compute with this process's {threads} torch threads (so that their numbers equal a local "
                f"run's), but no node of the Ray cluster has more than {largest:g} CPUs; run with "
                f"OMP_NUM_THREADS={max(1, int(largest))}"
            )
        task = ray.remote(num_cpus=threads, max_retries=RETRIES, retry_exceptions=False)(_with_threads)
        stored: dict[int, Any] = {}

        def reference(argument: Any) -> Any:
            if not isinstance(argument, Models):
                return argument
            if id(argument) not in stored:
                stored[id(argument)] = ray.put(argument)
            return stored[id(argument)]

        pending = {task.remote(function, threads, *map(reference, job)): index for index, job in enumerate(jobs)}
        with tqdm(total=len(jobs), desc=description, unit="task", disable=not progress) as bar:
            while pending:
                (done,), _ = ray.wait(list(pending), num_returns=1)
                index = pending.pop(done)
                yield index, ray.get(done)
                bar.update()


def _with_threads(function: Callable, threads: int, *arguments: Any) -> Any:
    import torch

    torch.set_num_threads(threads)
    return function(*arguments)


def episode_runner(address: str = LOCAL, chunks: int | None = None) -> Callable:
    """A drop-in for `safediff.evaluation.episodes.run_episodes` that splits the episodes into chunks (as
    many as the cluster runs at once unless `chunks` says), runs each as a Ray task and returns the
    episodes in order."""
    from safediff.evaluation.episodes import run_episodes

    def run(models: Models, scenario: str, config, episodes: int, seed: int = 0, progress: bool = True, **options):
        import torch

        with session(address) as ray:
            count = chunks or max(1, int(ray.cluster_resources().get("CPU", 1)) // torch.get_num_threads())
            parts = [part for part in np.array_split(np.arange(episodes), min(count, episodes)) if len(part)]
            jobs = [(models, scenario, config, len(part), seed + int(part[0])) for part in parts]
            results: list = [None] * len(jobs)

            def chunk(models, scenario, config, episodes, seed):
                return run_episodes(models, scenario, config, episodes, seed=seed, progress=False, **options)

            for index, episodes_of_chunk in run_tasks(
                chunk, jobs, address, f"{models.robot.name} {scenario} {config.method}", progress
            ):
                results[index] = episodes_of_chunk
        return [episode for part in results for episode in part]

    return run
