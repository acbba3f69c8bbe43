"""``irujax map-many``: many sequences, in process and on a local Ray cluster.

Three small SPD datasets are written with ``io.SpdWriter`` from the analytic scene of
``tests/pipeline_scene.py`` (two frames each); the third has every point cloud and image
truncated, so it cannot be mapped. The networks are the scene's fixed-weight NNX modules,
loaded through a test ``NetworkSource``. Every mapped sequence must equal what ``irujax map``
writes for it (``mapping.map_sequence`` + ``mapping.write_outputs``) byte for byte; only the
timings in ``summary.json`` may differ.
"""

import dataclasses
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from irujax import atomic, io, mapping, pipeline, scale
from irujax.errors import ConfigError, DataFormatError, IrujaxError, OutputExistsError
from irujax.types import Calibration, VectorMap
from tests import pipeline_scene as scene

W, H = 320, 180
T0 = 1626155124000000
SEQUENCES = (("a", "scene-a", "0000", 1), ("b", "scene-b", "0001", 2), ("c", "scene-c", "0002", 3))
NAMES = ("scene-a_0000", "scene-b_0001", "scene-c_0002")


def _calibration() -> Calibration:
    cal = scene.calibration(W, H)
    return Calibration(K=cal.K, image_size=cal.image_size, T_cam_lidar=cal.T_cam_lidar,
                       T_world_lidar=np.eye(4))  # fmt: skip


@dataclasses.dataclass(frozen=True)
class SceneNetworks:
    """The scene's fixed-weight networks (a ``scale.NetworkSource``; importable by workers)."""

    width: int = W
    height: int = H
    log_dir: str = ""  # when set, every load leaves a file <pid>-<n> there

    def load(self, cfg: pipeline.PipelineConfig) -> mapping.Networks:
        if self.log_dir:
            n = len(os.listdir(self.log_dir))
            Path(self.log_dir, f"{os.getpid()}-{n}").touch()
        cam, bev_net = scene.networks(scene.calibration(self.width, self.height))
        return mapping.Networks(cam, bev_net)


@dataclasses.dataclass(frozen=True)
class FlakyNetworks(SceneNetworks):
    """Fails to load once (an OSError, as a flaky file system would), then works."""

    marker: str = ""

    def load(self, cfg: pipeline.PipelineConfig) -> mapping.Networks:
        if not os.path.exists(self.marker):
            Path(self.marker).touch()
            raise OSError("transient read error")
        return super().load(cfg)


def _cfg() -> pipeline.PipelineConfig:
    return pipeline.PipelineConfig(grid=scene.GRID, chunk_size=2, point_bucket=4096)


def _write_dataset(root: Path, intersection: str, sequence_id: str, seed: int) -> None:
    cal = _calibration()
    img = scene.render_image(cal)
    rng = np.random.default_rng(seed)
    with io.SpdWriter(root) as w:
        for k in range(2):
            pts, inten = scene.lidar_points(rng, spacing=0.1)
            t = T0 + 100_000 * (k + 10 * seed)
            w.add_frame(frame_id=f"{10 * seed + k:06d}", sequence_id=sequence_id,
                        intersection=intersection, image=img, points=pts, intensity=inten,
                        calibration=cal, image_timestamp_us=t, pointcloud_timestamp_us=t)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory) -> Path:
    """ROOT/{a,b,c}: three one-sequence datasets; c's sensor files are all truncated."""
    root = tmp_path_factory.mktemp("units")
    for folder, loc, sid, seed in SEQUENCES:
        _write_dataset(root / folder, loc, sid, seed)
    side = root / "c" / "infrastructure-side"
    for f in list(side.glob("velodyne/*.pcd")) + list(side.glob("image/*.jpg")):
        f.write_bytes(f.read_bytes()[:40])
    return root


@pytest.fixture(scope="module")
def reference(datasets, tmp_path_factory) -> dict[str, Path]:
    """What ``irujax map`` writes for a and b (the same library calls, in this process)."""
    out = tmp_path_factory.mktemp("reference")
    nets = SceneNetworks().load(_cfg())
    refs = {}
    for folder, name in (("a", NAMES[0]), ("b", NAMES[1])):
        (seq,) = io.open_dataset(datasets / folder)
        smap = mapping.map_sequence(seq, _cfg(), nets)
        mapping.write_outputs(out / name, smap)
        refs[name] = out / name
    return refs


def _files(d: Path) -> list[Path]:
    """The files under ``d`` but irujax's output marker."""
    return sorted(p.relative_to(d) for p in d.rglob("*") if p.is_file() and p.name != atomic.MARKER)


def _without_timings(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("seconds", "seconds_total", "startup")}


def assert_same_outputs(got: Path, want: Path) -> None:
    assert atomic.is_irujax_output(got)  # map-many marks every folder it writes
    assert _files(got) == _files(want)
    for rel in _files(want):
        a, b = (got / rel).read_bytes(), (want / rel).read_bytes()
        if rel.name == "summary.json":  # timings differ from run to run; nothing else may
            assert _without_timings(json.loads(a)) == _without_timings(json.loads(b))
        else:
            assert a == b, f"{rel} differs"


def _records(manifest: dict) -> dict[str, dict]:
    return {r["name"]: r for r in manifest["sequences"]}


def _plan(root: Path):
    return scale.plan(scale.read_inputs(root))


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def test_folder_of_datasets_gives_one_task_per_sequence(datasets):
    entries = scale.read_inputs(datasets)
    assert [e.path.name for e in entries] == ["a", "b", "c"]
    tasks, failures = scale.plan(entries)
    assert [t.name for t in tasks] == list(NAMES)  # c opens; its files are broken
    assert failures == []
    assert [t.sequence.sequence_id for t in tasks] == ["0000", "0001", "0002"]
    # a dataset folder given directly is one dataset, not a folder of them
    (entry,) = scale.read_inputs(datasets / "b")
    assert entry.path == (datasets / "b").absolute()


def test_manifests_json_and_text(datasets, tmp_path):
    doc = [str(datasets / "a"), {"path": "../" + datasets.name + "/b", "sequence": "0001",
                                 "name": "unit-b"},
           {"path": str(datasets / "c"), "sequences": ["0002", "0099"]}]  # fmt: skip
    m = tmp_path / "m" / "units.json"
    m.parent.mkdir()
    (tmp_path / datasets.name).symlink_to(datasets)
    m.write_text(json.dumps({"datasets": doc}))
    tasks, failures = scale.plan(scale.read_inputs(m))
    assert [t.name for t in tasks] == ["scene-a_0000", "unit-b", "scene-c_0002"]
    (fail,) = failures
    assert fail["status"] == "failed" and fail["sequence_id"] == "0099"
    assert "no sequence '0099'" in fail["error"]
    txt = tmp_path / "units.txt"
    txt.write_text(f"# units\n{datasets / 'b'}   0001\n\n{datasets / 'a'}  # all of a\n")
    tasks, failures = scale.plan(scale.read_inputs(txt))
    assert [t.name for t in tasks] == ["scene-b_0001", "scene-a_0000"] and not failures


@pytest.mark.parametrize(
    "doc, field",
    [
        ("[1]", "[0]"),
        ('[{"path": "a", "seq": "1"}]', "[0]"),
        ('[{"path": ""}]', "[0].path"),
        ('[{"path": "a", "sequences": []}]', "[0].sequences"),
        ('[{"path": "a", "sequences": ["1", "2"], "name": "x"}]', "[0].name"),
        ('[{"path": "a", "name": "../x"}]', "[0].name"),
        ('{"units": []}', "datasets"),
        ("[]", "datasets"),
        ("[", None),
    ],
)
def test_bad_manifest_is_one_line_error(tmp_path, doc, field):
    m = tmp_path / "m.json"
    m.write_text(doc)
    with pytest.raises(IrujaxError) as e:
        scale.read_inputs(m)
    assert str(m) in str(e.value) and "\n" not in str(e.value)
    assert e.value.field == field


def test_unreadable_dataset_and_name_collisions(datasets, tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (root / "a").symlink_to(datasets / "a")
    (root / "broken" / "infrastructure-side").mkdir(parents=True)
    (root / "broken" / "infrastructure-side" / "data_info.json").write_text("[{")
    tasks, failures = scale.plan(scale.read_inputs(root))
    assert [t.name for t in tasks] == ["scene-a_0000"]
    (fail,) = failures
    assert fail["name"] == "broken" and "data_info.json" in fail["error"]
    (root / "a2").symlink_to(datasets / "a")
    with pytest.raises(ConfigError, match="two sequences map into 'scene-a_0000'"):
        scale.plan(scale.read_inputs(root))


# --------------------------------------------------------------------------------------------
# Local executor
# --------------------------------------------------------------------------------------------


def test_local_equals_map_reports_corrupt_and_resumes(datasets, reference, tmp_path):
    out = tmp_path / "out"
    tasks, failures = _plan(datasets)
    job = scale.MapJob(out=out, cfg=_cfg(), networks=SceneNetworks())
    seen = []
    loads = tmp_path / "loads"
    loads.mkdir()
    job = dataclasses.replace(job, networks=SceneNetworks(log_dir=str(loads)))
    manifest = scale.map_many(tasks, job, retries=1, on_result=seen.append)
    assert len(os.listdir(loads)) == 1  # once for the run, not once per sequence
    recs = _records(manifest)
    assert [r["name"] for r in seen] == list(NAMES)
    for name in NAMES[:2]:
        assert recs[name]["status"] == "done" and recs[name]["attempts"] == 1
        assert_same_outputs(out / name, reference[name])
        assert recs[name]["elements"] == json.loads(
            (reference[name] / "summary.json").read_text())["elements"]
    bad = recs[NAMES[2]]
    assert bad["status"] == "failed" and bad["output"] is None
    assert bad["attempts"] == 1  # bad data is not retried
    assert "no frame of the sequence could be read" in bad["error"]
    assert manifest["failures"] == [{"name": NAMES[2], "dataset": str(datasets / "c"),
                                     "error": bad["error"]}]  # fmt: skip
    assert not (out / NAMES[2]).exists()
    assert not any(p.name.endswith(".partial") for p in out.iterdir())
    assert json.loads((out / scale.MANIFEST_NAME).read_text()) == manifest
    assert manifest["counts"] == {"done": 2, "skipped": 0, "failed": 1, "pending": 0}

    # a rerun skips the finished sequences and leaves their files alone
    stamp = {n: (out / n / "summary.json").stat().st_mtime_ns for n in NAMES[:2]}
    manifest2 = scale.map_many(*_plan(datasets)[:1], job)
    recs2 = _records(manifest2)
    assert [recs2[n]["status"] for n in NAMES] == ["skipped", "skipped", "failed"]
    assert {n: (out / n / "summary.json").stat().st_mtime_ns for n in NAMES[:2]} == stamp
    assert recs2[NAMES[0]]["elements"] == recs[NAMES[0]]["elements"]

    # another config is not silently taken as finished
    job3 = dataclasses.replace(job, cfg=dataclasses.replace(_cfg(), chunk_size=3))
    recs3 = _records(scale.map_many(tasks[:1], job3))
    assert recs3[NAMES[0]]["status"] == "failed"
    assert "differs in chunk_size" in recs3[NAMES[0]]["error"]
    # --force remaps (and reproduces the same files)
    recs4 = _records(scale.map_many(tasks[:1], dataclasses.replace(job, force=True)))
    assert recs4[NAMES[0]]["status"] == "done"
    assert_same_outputs(out / NAMES[0], reference[NAMES[0]])


def test_transient_failure_is_retried(datasets, reference, tmp_path):
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=tmp_path / "out", cfg=_cfg(),
                       networks=FlakyNetworks(marker=str(tmp_path / "flaky")))  # fmt: skip
    recs = _records(scale.map_many(tasks[:2], job, retries=1))
    assert recs[NAMES[0]]["status"] == "done" and recs[NAMES[0]]["attempts"] == 2
    assert recs[NAMES[1]]["attempts"] == 1
    assert_same_outputs(tmp_path / "out" / NAMES[0], reference[NAMES[0]])
    # without retries the transient error is reported, with its type
    job0 = dataclasses.replace(job, out=tmp_path / "out0",
                               networks=FlakyNetworks(marker=str(tmp_path / "flaky0")))  # fmt: skip
    m = scale.map_many(tasks[:2], job0, retries=0)
    recs0 = _records(m)
    assert recs0[NAMES[0]]["status"] == "failed"
    assert recs0[NAMES[0]]["error"] == "OSError: transient read error"
    assert recs0[NAMES[1]]["status"] == "done"  # the others go on
    assert [f["name"] for f in m["failures"]] == [NAMES[0]]


def test_unloadable_networks_stop_the_run(datasets, tmp_path):
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=tmp_path / "out", cfg=_cfg(),
                       networks=scale.NetworkSpec(camera=str(tmp_path / "nope"), bev=str(tmp_path)))
    with pytest.raises(ConfigError, match="cannot load the networks"):
        scale.map_many(tasks, job)
    m = json.loads((tmp_path / "out" / scale.MANIFEST_NAME).read_text())
    assert m["counts"]["failed"] == 1 and m["counts"]["pending"] == 2


def test_output_root_is_not_taken_over(datasets, tmp_path):
    tasks, _ = _plan(datasets)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "mine.txt").write_text("user data")
    job = scale.MapJob(out=tmp_path / "out", cfg=_cfg(), networks=SceneNetworks())
    with pytest.raises(OutputExistsError):
        scale.map_many(tasks, job)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mine.txt"]
    # an existing folder of a sequence that is not a finished output is reported, not replaced
    (tmp_path / "out2" / NAMES[0]).mkdir(parents=True)
    (tmp_path / "out2" / NAMES[0] / "notes.txt").write_text("x")
    (tmp_path / "out2" / scale.MANIFEST_NAME).write_text("{}")
    recs = _records(scale.map_many(tasks[:1], dataclasses.replace(job, out=tmp_path / "out2")))
    assert recs[NAMES[0]]["status"] == "failed" and "did not write" in recs[NAMES[0]]["error"]
    assert (tmp_path / "out2" / NAMES[0] / "notes.txt").read_text() == "x"
    # not even with --force: the folder holds no marker, so irujax did not write it (it
    # used to be replaced)
    recs = _records(scale.map_many(tasks[:1], dataclasses.replace(job, out=tmp_path / "out2",
                                                                   force=True)))
    assert recs[NAMES[0]]["status"] == "failed" and "did not write" in recs[NAMES[0]]["error"]
    assert sorted(p.name for p in (tmp_path / "out2" / NAMES[0]).iterdir()) == ["notes.txt"]


def test_previous_flags_changed_intersections(datasets, reference, tmp_path):
    from irujax.export import read_map, write_geojson

    out = tmp_path / "out"
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=out, cfg=_cfg(), networks=SceneNetworks())
    scale.map_many(tasks[:2], job)
    prev = tmp_path / "prev"
    for name in NAMES[:2]:
        (prev / name).mkdir(parents=True)
    (prev / NAMES[1] / "map.geojson").write_bytes((out / NAMES[1] / "map.geojson").read_bytes())
    vmap = read_map(out / NAMES[0] / "map.geojson")
    assert len(vmap) >= 2
    kept = [e for i, e in enumerate(vmap.elements) if i != 0]  # the previous map had no 0 ...
    shifted = dataclasses.replace(kept[0], points=kept[0].points + [1.2, 1.2])  # ... and 1 moved
    write_geojson(prev / NAMES[0] / "map.geojson",
                  VectorMap([shifted, *kept[1:]], frame=vmap.frame))  # fmt: skip
    with pytest.raises(ConfigError, match="not --out itself"):
        scale.map_many(tasks, job, previous=out)
    m = scale.map_many(tasks, job, previous=prev)  # a and b finished: only compared
    recs = _records(m)
    a, b = recs[NAMES[0]], recs[NAMES[1]]
    assert a["status"] == b["status"] == "skipped"
    assert a["changed"] is True and b["changed"] is False
    assert a["changes"]["added"] == 1 and a["changes"]["moved"] == 1
    assert a["changes"]["removed"] == a["changes"]["changed_class"] == 0
    assert sum(b["changes"][k] for k in ("added", "removed", "moved", "changed_class")) == 0
    assert m["counts"]["changed"] == 1
    rep = json.loads((out / scale.CHANGES_DIR / NAMES[0] / "changes.json").read_text())
    assert rep["counts"] == a["changes"]
    assert (out / scale.CHANGES_DIR / NAMES[0] / "changes.png").is_file()
    assert recs[NAMES[2]]["changed"] is None


def test_actor_plan_asks_for_gpus_when_the_cluster_has_them():
    p = scale.actor_plan({"CPU": 64.0, "GPU": 8.0}, 100)
    assert (p.actors, p.num_gpus, p.num_cpus, p.env_vars) == (8, 1.0, 1.0, {})
    p = scale.actor_plan({"CPU": 64.0, "GPU": 8.0}, 100, num_gpus_per_task=0.5)
    assert p.actors == 16 and p.env_vars == {"XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    assert scale.actor_plan({"CPU": 64.0, "GPU": 8.0}, 3).actors == 3
    p = scale.actor_plan({"CPU": 6.0}, 100, num_cpus_per_task=2.0)
    assert (p.actors, p.num_gpus) == (3, 0.0)
    assert scale.actor_plan({"CPU": 1.0}, 5, num_cpus_per_task=4.0).actors == 1
    with pytest.raises(ConfigError, match="has no GPU"):
        scale.actor_plan({"CPU": 4.0}, 5, num_gpus_per_task=1.0)


def test_ray_missing_is_a_clear_error(monkeypatch, datasets, tmp_path):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=tmp_path / "out", cfg=_cfg(), networks=SceneNetworks())
    with pytest.raises(ConfigError, match="Ray is not installed"):
        scale.map_many(tasks, job, executor="ray")


# --------------------------------------------------------------------------------------------
# Ray
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    ray = pytest.importorskip("ray")
    crash_dir = tmp_path_factory.mktemp("crash")
    old = os.environ.get(scale.CRASH_DIR_ENV)
    os.environ[scale.CRASH_DIR_ENV] = str(crash_dir)  # inherited by the workers
    with warnings.catch_warnings():  # Ray forks + execs its daemons: safe, but JAX warns
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)  # fmt: skip
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield crash_dir
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop(scale.CRASH_DIR_ENV, None)
        else:
            os.environ[scale.CRASH_DIR_ENV] = old


@pytest.mark.slow
def test_ray_equals_map_survives_a_crash_and_resumes(ray_cluster, datasets, reference, tmp_path):
    import jax

    (ray_cluster / f"{NAMES[1]}.crash").touch()  # b's worker dies on its first attempt
    (ray_cluster / f"{NAMES[0]}.crash").write_text("3")  # a's on its first three
    out = tmp_path / "out"
    loads = tmp_path / "loads"
    loads.mkdir()
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=out, cfg=_cfg(), networks=SceneNetworks(log_dir=str(loads)),
                       compilation_cache=Path(jax.config.jax_compilation_cache_dir))  # fmt: skip
    manifest = scale.map_many(tasks, job, executor="ray", retries=1)
    recs = _records(manifest)
    assert (ray_cluster / f"{NAMES[1]}.crashed").is_file()  # b did crash ...
    assert recs[NAMES[1]]["status"] == "done", recs[NAMES[1]]  # ... and was retried
    assert_same_outputs(out / NAMES[1], reference[NAMES[1]])
    # a killed its worker twice (the first try and Ray's one retry): reported, others go on
    assert recs[NAMES[0]]["status"] == "failed"
    assert "Ray retried it 1 time(s)" in recs[NAMES[0]]["error"]
    assert (ray_cluster / f"{NAMES[0]}.crash").read_text() == "1"
    assert recs[NAMES[2]]["status"] == "failed"
    assert "no frame of the sequence could be read" in recs[NAMES[2]]["error"]
    assert [f["name"] for f in manifest["failures"]] == [NAMES[0], NAMES[2]]
    assert not (out / NAMES[0]).exists()
    # networks are loaded once per worker process, never per task
    pids = [p.name.split("-")[0] for p in loads.iterdir()]
    assert len(pids) == len(set(pids))

    rerun = _records(scale.map_many(tasks, job, executor="ray", retries=1))
    assert [rerun[n]["status"] for n in NAMES] == ["done", "skipped", "failed"]
    assert_same_outputs(out / NAMES[0], reference[NAMES[0]])
    assert not any(p.name.endswith(".partial") for p in out.iterdir())


def test_ray_refuses_loaded_networks(ray_cluster, datasets, tmp_path):
    tasks, _ = _plan(datasets)
    job = scale.MapJob(out=tmp_path / "out", cfg=_cfg(), networks=SceneNetworks().load(_cfg()))
    with pytest.raises(ConfigError, match="NetworkSpec"):
        scale.map_many(tasks[:1], job, executor="ray")


def test_bad_manifest_errors_are_data_format_errors(tmp_path):
    m = tmp_path / "m.txt"
    m.write_text("   \n# nothing\n")
    with pytest.raises(DataFormatError, match="lists no datasets"):
        scale.read_inputs(m)


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------

CLI_SET = ["--set", "grid.y_min=-8.0", "--set", "grid.nx=400", "--set", "grid.ny=160",
           "--set", "chunk_size=2", "--set", "point_bucket=4096"]  # fmt: skip


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> Path:
    """A tiny untrained BEV U-Net saved as a real checkpoint (the CLI loads it from disk)."""
    from flax import nnx

    from irujax import models
    from irujax.types import CLASS_NAMES

    root = tmp_path_factory.mktemp("checkpoints")
    sizes = {"base": 4, "depth": 2, "max_width": 8}
    for modality, cin, size in (("bev", 2, [scene.GRID.ny, scene.GRID.nx]),):
        model = models.build("unet", in_channels=cin, rngs=nnx.Rngs(1), **sizes)
        models.save(root / modality, model, {
            "architecture": "unet", "sizes": sizes, "modality": modality, "in_channels": cin,
            "num_classes": 4, "class_names": list(CLASS_NAMES), "input_size": size})  # fmt: skip
    return root


def test_cli_map_many_equals_irujax_map(datasets, checkpoints, tmp_path, capsys):
    from irujax.cli import main

    nets = ["--modality", "lidar", "--bev-model", str(checkpoints / "bev")]
    assert main(["-q", "map", str(datasets / "a"), "--out", str(tmp_path / "a"), *nets,
                 *CLI_SET]) == 0  # fmt: skip
    out = tmp_path / "many"
    argv = ["map-many", str(datasets), "--out", str(out), *nets, *CLI_SET]
    assert main(argv) == 1  # one sequence failed
    text = capsys.readouterr().out
    assert "2 mapped, 0 already done, 1 failed" in text
    assert f"failed: {NAMES[2]}: " in text
    assert_same_outputs(out / NAMES[0], tmp_path / "a")
    m = json.loads((out / scale.MANIFEST_NAME).read_text())
    assert [r["status"] for r in m["sequences"]] == ["done", "done", "failed"]
    assert main(["-q", *argv]) == 1
    m = json.loads((out / scale.MANIFEST_NAME).read_text())
    assert [r["status"] for r in m["sequences"]] == ["skipped", "skipped", "failed"]
    # user errors are one line and exit 2
    assert main(["map-many", str(tmp_path / "nowhere"), "--out", str(out)]) == 2
    assert main(["map-many", str(datasets), "--out", str(out), "--address", "auto"]) == 2
    assert main(["map-many", str(datasets), "--out", str(out), "--camera-model",
                 str(tmp_path / "no-such-checkpoint")]) == 2  # fmt: skip
    # an output root inside the input datasets would be replaced by --force: refused
    before = sorted(p.relative_to(datasets) for p in datasets.rglob("*"))
    inside = sorted(p for p in datasets.iterdir() if p.is_dir())[0] / "maps"
    assert main(["map-many", str(datasets), "--out", str(inside), "--force", "-q"]) == 2
    assert sorted(p.relative_to(datasets) for p in datasets.rglob("*")) == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("irujax: error: ") for line in err)
    assert "--camera-model" in err[2] and "--address" in err[1] and "--out" in err[3]
