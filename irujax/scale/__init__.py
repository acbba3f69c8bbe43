"""Mapping many sequences: in this process or on a Ray cluster (``irujax map-many``).

An operator re-maps hundreds of roadside units and wants every intersection's map, a record
of what was done, and which intersections' markings changed. This package is the library side
of ``irujax map-many``:

1. ``read_inputs(path)``: a folder of dataset directories (or one dataset), or a manifest
   listing them (JSON or text) -> ``DatasetEntry`` s.
2. ``plan(entries)``: opens every dataset (``irujax.io.open_dataset``) and makes one
   ``SequenceTask`` per sequence, named like ``irujax map`` names its per-sequence folders
   (``<intersection>_<sequence>``); datasets that cannot be opened become failures.
3. ``map_many(tasks, job, executor=...)``: maps every task with exactly what ``irujax map``
   runs (``mapping.map_sequence`` + ``mapping.write_outputs`` with the same config), each into
   ``OUT/<name>/`` atomically (``atomic.output_directory``), and keeps ``OUT/manifest.json``
   up to date. Finished sequences (a complete ``OUT/<name>/`` with its ``summary.json``,
   mapped with the same config) are skipped, so a rerun resumes. With ``previous`` each map is
   compared with ``previous/<name>/map.geojson`` (``irujax.changes``), the report written to
   ``OUT/changes/<name>/`` and the manifest says whether the markings changed: ``changed`` is
   true only for confident changes, those both maps' evidence (the ``coverage.npz`` beside
   each ``map.geojson``) stands behind; differences one map did not see are ``unobserved``.

Executors:

- ``local``: a plain loop in this process; the networks are loaded once.
- ``ray``: a pool of Ray actors, each holding the networks (loaded once per actor process),
  mapping one sequence per actor task. Each actor asks for ``num_gpus_per_task`` GPUs (by
  default 1 when the cluster has GPUs, else none) and ``num_cpus_per_task`` CPUs; the pool
  has as many actors as the cluster fits at the start. An actor whose process dies (a crash,
  an out-of-memory kill) is restarted by Ray and its task retried (``max_task_retries``);
  Ray is imported only there (``irujax.scale.executors``).

Retries: a task that fails with an unexpected exception is resubmitted up to ``retries``
times (application-level retry); a task that fails with an ``IrujaxError`` (bad data, an
existing output) is not, because it would fail again. Failed tasks are reported in the
manifest (``failures``, one line each) without stopping the others.

Test hook: ``irujax.scale.executors`` (the environment variable
``IRUJAX_TEST_CRASH_DIR`` makes a Ray actor kill its own process; nothing happens
unless it is set).

The modules, in the order of a run:

- ``inputs``: ``read_inputs``, ``read_manifest``, ``plan``, the tasks and their names;
- ``task``: the networks of a worker and ``map_one``, the work of one task;
- ``executors``: ``run_local`` and ``run_ray`` (``actor_plan``, ``MapperActor``);
- ``run``: ``map_many``, the manifest, and ``finished``, which makes a rerun resume.
"""

from irujax.scale.executors import CRASH_DIR_ENV, ActorPlan, MapperActor, actor_plan, import_ray
from irujax.scale.inputs import (
    CHANGES_DIR,
    MANIFEST_NAME,
    DatasetEntry,
    SequenceTask,
    check_name,
    plan,
    read_inputs,
    read_manifest,
    task_name,
)
from irujax.scale.run import EXECUTORS, MANIFEST_VERSION, finished, map_many
from irujax.scale.task import MapJob, NetworkSource, NetworkSpec, map_one

__all__ = [
    "CHANGES_DIR",
    "CRASH_DIR_ENV",
    "EXECUTORS",
    "MANIFEST_NAME",
    "MANIFEST_VERSION",
    "ActorPlan",
    "DatasetEntry",
    "MapJob",
    "MapperActor",
    "NetworkSource",
    "NetworkSpec",
    "SequenceTask",
    "actor_plan",
    "check_name",
    "finished",
    "import_ray",
    "map_many",
    "map_one",
    "plan",
    "read_inputs",
    "read_manifest",
    "task_name",
]
