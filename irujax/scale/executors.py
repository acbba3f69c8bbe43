"""The executors of ``irujax map-many``: ``run_local`` (a loop in this process) and
``run_ray`` (a pool of Ray actors, each holding the networks), both yielding ``(task, result)``
pairs of ``irujax.scale.task.map_one``, with retries.

Test hook: when the environment variable ``IRUJAX_TEST_CRASH_DIR`` names a folder, a Ray
actor about to map sequence ``NAME`` that finds the file ``NAME.crash`` there kills its own
process (``os._exit``), as a crashed worker would. The file holds how many times to crash
(empty: once); it counts down and is renamed to ``NAME.crashed`` at the last crash. Nothing
happens unless such a file exists.
"""

import collections
import dataclasses
import logging
import os
import socket
import time
import warnings
from pathlib import Path
from typing import Any

from irujax import mapping
from irujax.errors import ConfigError, IrujaxError
from irujax.scale.inputs import SequenceTask
from irujax.scale.task import MapJob, map_one, one_line

log = logging.getLogger(__name__)

CRASH_DIR_ENV = "IRUJAX_TEST_CRASH_DIR"
"""An environment variable naming a folder of crash files (the test hook above)."""


def run_local(tasks: list[SequenceTask], job: MapJob, retries: int):
    for task in tasks:
        for attempt in range(1, retries + 2):
            res = map_one(task, job)
            res["attempts"] = attempt
            if res["status"] == "done" or not res["retryable"] or res["fatal"]:
                break
            log.info("%s: attempt %d failed (%s); retrying", task.name, attempt, res["error"])
        yield task, res


def import_ray():
    """``ray``, or a one-line ``IrujaxError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("Ray is not installed; pip install 'irujax[ray]' (or ray>=2.40), or "
                          "use --executor local", field="--executor") from None  # fmt: skip
    return ray


@dataclasses.dataclass(frozen=True)
class ActorPlan:
    """How many mapping actors a cluster gets and what each asks for."""

    actors: int
    num_cpus: float
    num_gpus: float
    env_vars: dict


def actor_plan(resources: dict, num_tasks: int, *, num_gpus_per_task: float | None = None,
               num_cpus_per_task: float = 1.0) -> ActorPlan:  # fmt: skip
    """The actor pool for ``resources`` (``ray.cluster_resources()``) and ``num_tasks`` tasks.

    GPUs are asked for when the cluster has them: ``num_gpus_per_task`` defaults to 1 there
    and 0 elsewhere. The pool has ``floor(GPU / num_gpus)`` actors (or ``floor(CPU /
    num_cpus)`` without GPUs), at least 1 and at most ``num_tasks``. Actors sharing a GPU
    (``0 < num_gpus < 1``) get ``XLA_PYTHON_CLIENT_PREALLOCATE=false`` so that JAX does not
    grab most of the card for each of them.

    >>> actor_plan({"CPU": 16.0, "GPU": 2.0}, 10)
    ActorPlan(actors=2, num_cpus=1.0, num_gpus=1.0, env_vars={})
    >>> actor_plan({"CPU": 2.0}, 10).actors
    2

    Raises:
      ConfigError: GPUs asked for on a cluster without any, or a non-positive CPU request.
    """
    gpus = float(resources.get("GPU", 0.0))
    cpus = float(resources.get("CPU", 0.0))
    if not num_cpus_per_task > 0:
        raise ConfigError(f"must be > 0, got {num_cpus_per_task}", field="--num-cpus-per-task")
    per_gpu = (1.0 if gpus > 0 else 0.0) if num_gpus_per_task is None else float(num_gpus_per_task)
    if per_gpu < 0:
        raise ConfigError(f"must be >= 0, got {per_gpu}", field="--num-gpus-per-task")
    if per_gpu > 0 and gpus == 0:
        raise ConfigError(f"{per_gpu:g} GPU(s) per task asked for, but the Ray cluster has no "
                          "GPU", field="--num-gpus-per-task")  # fmt: skip
    slots = int(gpus // per_gpu) if per_gpu > 0 else int(cpus // num_cpus_per_task)
    env = {"XLA_PYTHON_CLIENT_PREALLOCATE": "false"} if 0 < per_gpu < 1 else {}
    return ActorPlan(actors=max(1, min(num_tasks, slots)), num_cpus=float(num_cpus_per_task),
                     num_gpus=per_gpu, env_vars=env)  # fmt: skip


def _maybe_crash(name: str) -> None:
    """The test hook of the module docstring (``IRUJAX_TEST_CRASH_DIR``)."""
    folder = os.environ.get(CRASH_DIR_ENV)
    if not folder:
        return
    marker = Path(folder) / f"{name}.crash"
    try:
        text = marker.read_text().strip()
    except FileNotFoundError:
        return
    left = (int(text) if text else 1) - 1
    if left > 0:
        marker.write_text(str(left))
    else:
        os.replace(marker, marker.with_suffix(".crashed"))
    os._exit(17)


class MapperActor:
    """A Ray actor: holds the networks of its process and maps one sequence per call."""

    def __init__(self, job: MapJob):
        from irujax import runtime

        self.job = job
        self.error: str | None = None
        try:
            runtime.enable_compilation_cache(job.compilation_cache)
            if job.device is not None:
                runtime.select_device(job.device)
        except IrujaxError as e:  # reported by map(): an actor that raises here just dies
            self.error = f"worker set-up failed on {socket.gethostname()}: {e}"

    def map(self, task: SequenceTask) -> dict:
        if self.error is not None:
            return {"status": "failed", "elements": None, "seconds": 0.0, "modality": None,
                    "notes": [], "error": self.error, "retryable": False, "fatal": True,
                    "host": socket.gethostname()}  # fmt: skip
        _maybe_crash(task.name)
        return map_one(task, self.job)


def _ray_failure(e: BaseException, retries: int) -> dict:
    """The result of a task Ray could not run (its worker died ``retries + 1`` times)."""
    return {"status": "failed", "elements": None, "seconds": None, "modality": None,
            "notes": [], "error": f"{one_line(e)} (Ray retried it {retries} time(s))",
            "retryable": False, "fatal": False, "host": None}  # fmt: skip


def run_ray(tasks: list[SequenceTask], job: MapJob, retries: int, *, address: str | None,
             num_gpus_per_task: float | None, num_cpus_per_task: float):  # fmt: skip
    ray = import_ray()
    if isinstance(job.networks, mapping.Networks):
        raise ConfigError("the Ray executor loads networks in its workers: pass a NetworkSpec "
                          "(or another NetworkSource), not loaded Networks", field="networks")
    started = False
    if not ray.is_initialized():
        with warnings.catch_warnings():  # Ray's fork + exec of its daemons is safe with JAX
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                    category=RuntimeWarning)  # fmt: skip
            ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        ap = actor_plan(ray.cluster_resources(), len(tasks), num_gpus_per_task=num_gpus_per_task,
                        num_cpus_per_task=num_cpus_per_task)  # fmt: skip
        log.info("Ray: %d mapping actor(s), %g CPU + %g GPU each", ap.actors, ap.num_cpus,
                 ap.num_gpus)  # fmt: skip
        # An actor process that dies is restarted and its task retried, up to `retries`
        # times in the actor's life; an actor Ray gave up on is replaced by a fresh one
        # (at most once per task), so a sequence that kills every worker fails alone.
        options: dict[str, Any] = {"num_cpus": ap.num_cpus, "num_gpus": ap.num_gpus,
                                   "max_restarts": retries, "max_task_retries": retries}  # fmt: skip
        if ap.env_vars:
            options["runtime_env"] = {"env_vars": ap.env_vars}
        Actor = ray.remote(MapperActor)
        idle = [Actor.options(**options).remote(job) for _ in range(ap.actors)]
        spare = len(tasks)
        queue = collections.deque((t, 1) for t in tasks)
        pending: dict[Any, tuple[SequenceTask, Any, int]] = {}

        def submit():
            while idle and queue:
                task, attempt = queue.popleft()
                actor = idle.pop()
                pending[actor.map.remote(task)] = (task, actor, attempt)

        submit()
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            task, actor, attempt = pending.pop(ref)
            try:
                res = ray.get(ref)
                idle.append(actor)
            except ray.exceptions.RayError as e:
                res = _ray_failure(e, retries)
                if isinstance(e, ray.exceptions.RayActorError):
                    ray.kill(actor, no_restart=True)
                    if spare > 0:
                        spare -= 1
                        idle.append(Actor.options(**options).remote(job))
                else:
                    idle.append(actor)
            if res["status"] != "done" and res["retryable"] and attempt <= retries:
                log.info("%s: attempt %d failed (%s); retrying", task.name, attempt, res["error"])
                queue.appendleft((task, attempt + 1))
            else:
                res["attempts"] = attempt
                yield task, res
                if res["fatal"]:
                    return
            submit()
        for task, attempt in queue:  # only when every actor was lost
            res = _ray_failure(RuntimeError("no Ray worker left to map it"), retries)
            res["attempts"] = attempt - 1
            yield task, res
    finally:
        if started:
            ray.shutdown()
