"""The paper's tables, reproduced with irujax on the 7 benchmark intersections (or another suite).

    python -m eval.benchmark                      # the full run (CPU: about an hour)
    python -m eval.benchmark --quick              # 2 scenes, 20 frames, small images (minutes)
    python -m eval.benchmark --data DIR           # any SPD-layout datasets with maps in DIR
    python -m eval.benchmark --suite independent  # scenes irujax did not write (--root DIR)

Tables (Markdown + JSON + PNG plots in --out), each with the paper's numbers beside ours:

- Table 1: mIoU per modality (camera, lidar, fusion) at 50 frames, pooled over intersections,
  with per-class IoU, AP (CD < 1.0 m and IoU > 0.1) and one-way Chamfer CD_pred;
- Table 2: per-class IoU for each network x modality whose checkpoints are available
  (``--checkpoints DIR`` holding ``<arch>_camera`` / ``<arch>_bev`` directories written by
  ``python -m train.segnet``; the shipped defaults always run);
- Table 4: fusion mIoU and mapping time for 1/10/20/50/100 frames (compilation excluded:
  every configuration is mapped once to warm up, then timed);
- Table 5: ground-point density and fusion mIoU per distance band (15-25 ... 55-65 m),
  single frame and 50 frames;
- ablations beyond the paper: the LiDAR intensity gate of data-level fusion off (the paper's
  plain union) and vector-level result fusion instead of point-level.

The benchmark sequences are simulated once into ``--data`` (default
``~/.cache/irujax/benchmark``) with the seeds of ``irujax.sim.suite.BENCHMARK``; the
networks never saw them (their training seeds are disjoint). Everything else is the same
command a user runs on real data: sequences are read from disk, ground truth comes from the
V2X-Seq map JSON of each dataset.

Suites (``--suite``):

- ``benchmark`` (default): the simulated intersections above; Tables 1, 2 and 5 at
  min(50, frames) frames, Table 4 at 1/10/20/50/100 frames.
- ``independent``: every SPD sequence with a V2X-Seq map (``maps/*.json``) in the
  subfolders of ``--root`` (default ``tests/data/independent/``; its README.md says what
  belongs there: scenes written by a program other than irujax, never trained on or tuned
  to). Nothing is simulated; Tables 1, 2 and 5 use every frame of each scene, Table 4 1, 10,
  20 frames (those shorter than the longest scene) and all. A root without such a scene is
  a one-line error.

Frames, in both suites: every frame a branch can use (``irujax.mapping.select_records``):
point clouds without a paired image feed the LiDAR branch, images without a point cloud the
camera branch by inverse perspective mapping; Table 1 says how many of each each modality
used. Where a suite's sequences have unpaired frames, an ablation maps them with pairs only
(what irujax did before).
"""

import argparse
import dataclasses
import json
import logging
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("eval.benchmark")

SUITES = ("benchmark", "independent")
DEFAULT_INDEPENDENT_ROOT = Path(__file__).resolve().parents[1] / "tests" / "data" / "independent"
"""The independent suite's default ``--root`` (this checkout's ``tests/data/independent/``)."""

PAPER = {
    "table1_miou": {"camera": 0.545, "lidar": 0.433, "fusion": 0.592},
    "table2": {  # modality -> model -> (ped, stop, div)
        "camera": {"unet": (0.356, 0.157, 0.216), "pidnet": (0.348, 0.324, 0.532),
                   "vit_adapter": (0.364, 0.383, 0.545)},
        "lidar": {"unet": (0.206, 0.103, 0.265), "pidnet": (0.186, 0.213, 0.407),
                  "vit_adapter": (0.229, 0.224, 0.433)},
        "fusion": {"unet": (0.386, 0.325, 0.102), "pidnet": (0.368, 0.389, 0.356),
                   "vit_adapter": (0.402, 0.422, 0.592)},
    },  # fmt: skip
    "table4": {"frames": [1, 10, 20, 50, 100], "mIoU": [0.268, 0.324, 0.423, 0.475, 0.498],
               "seconds": [0.321, 3.124, 5.432, 15.378, 33.459]},  # fmt: skip
    "table5": {"bands": ["15-25", "25-35", "35-45", "45-55", "55-65"],
               "density": [54, 42, 25, 20, 11], "mIoU": [0.891, 0.802, 0.742, 0.546, 0.213]},  # fmt: skip
    "note": "Paper Table 1's text reports fusion ~4 points over image-only and ~18 over "
            "LiDAR-only mIoU; Table 2's Div. column of the multimodal ViT-A row is 0.592. The "
            "paper's numbers come from real RS-seq data with NavInfo-trained networks; ours from "
            "simulated intersections with networks trained on other simulated intersections.",
}
CLASSES = ("lane_divider", "stop_line", "ped_crossing")


def ensure_sequences(data: Path, scenes: list[str], frames: int, image_size: tuple[int, int]):
    """Simulates the benchmark scenes into ``data/<name>`` unless they are there already."""
    from tqdm import tqdm

    from irujax import atomic
    from irujax.sim import scene_by_name
    from irujax.sim.sequence import simulate_sequence
    from irujax.sim.suite import BENCHMARK

    for name in scenes:
        out = data / name
        marker = out / "benchmark.json"
        want = {"scene": name, "seed": BENCHMARK[name].seed, "frames": frames,
                "image_size": list(image_size)}  # fmt: skip
        if marker.is_file() and json.loads(marker.read_text()) == want:
            continue
        with atomic.output_directory(out, force=True) as tmp:
            scene = scene_by_name(name, frames=frames, image_size=image_size)
            with tqdm(total=frames, desc=f"simulate {name}", unit="frame", leave=False) as bar:
                simulate_sequence(tmp, scene, on_frame=lambda i: bar.update(1))
            atomic.write_json(tmp / "benchmark.json", want)


def open_sequences(data: Path, names: list[str] | None, *, unpaired: str = "keep",
                   skip_non_datasets: bool = False):  # fmt: skip
    """The sequences with a ground-truth map in ``data/<name>`` (every subfolder without
    ``names``). ``skip_non_datasets``: a subfolder without any ``data_info.json`` is passed
    over (a suite's root may hold other files); any other problem is an error."""
    from irujax import io
    from irujax.errors import MissingDataError

    seqs = []
    dirs = [data / n for n in names] if names else sorted(p for p in data.iterdir() if p.is_dir())
    for d in dirs:
        try:
            found = io.open_dataset(d, missing_sensor_files="skip", unpaired=unpaired)
        except MissingDataError as e:
            here = Path(os.path.normpath(os.path.abspath(d)))
            if skip_non_datasets and e.field == "data_info.json" and e.path == here:
                log.info("not a dataset, skipped: %s", d)
                continue
            raise
        seqs += [s for s in found if s.map_path is not None]
    return seqs


def independent_sequences(root: Path, *, unpaired: str = "keep"):
    """The independent suite's sequences under ``root`` (module docstring).

    Raises:
      MissingDataError: ``root`` is not a directory, or holds no SPD sequence with a map.
    """
    from irujax.errors import MissingDataError

    if not root.is_dir():
        raise MissingDataError("not a directory", path=root, field="--root")
    seqs = open_sequences(root, None, unpaired=unpaired, skip_non_datasets=True)
    if not seqs:
        raise MissingDataError("no SPD sequence with a V2X-Seq map (<scene>/maps/*.json) in its "
                               "subfolders; see README.md there", path=root, field="--root")  # fmt: skip
    return seqs


class Runner:
    """Maps sequences with a config and networks, evaluates them, times them."""

    def __init__(self, seqs, nets_by_arch):
        self.seqs = seqs
        self.nets_by_arch = nets_by_arch
        self._warm: set = set()  # (arch, config) pairs already mapped: their programs compiled

    def run(self, cfg, arch="default", *, timed=False):
        """Maps every sequence; returns (evaluation pooled over sequences, per-sequence
        seconds (warm, when ``timed``), the results). A timed run maps each sequence once
        untimed first, unless an earlier run with the same config and networks compiled it."""
        from irujax.metrics import evaluation as metrics
        from irujax import mapping

        nets = self.nets_by_arch[arch]
        warm = (arch, cfg) in self._warm
        preds, gts, secs, results = [], [], [], []
        for seq in self.seqs:
            if timed:
                if not warm:
                    mapping.map_sequence(seq, cfg, nets)
                t = time.perf_counter()
                smap = mapping.map_sequence(seq, cfg, nets)
                secs.append(time.perf_counter() - t)
            else:
                smap = mapping.map_sequence(seq, cfg, nets)
            gt = mapping.ground_truth(smap)
            preds.append(smap.vector_map)
            gts.append(gt)
            results.append(smap)
        self._warm.add((arch, cfg))
        return metrics.evaluate(preds, gts), secs, results


def _row(ev, results=None) -> dict:
    pc = ev["per_class"]
    row = {
        "mIoU": ev["mean"]["mIoU"],
        "mAP": ev["mean"]["mAP"],
        "IoU": {c: pc[c]["iou"] for c in CLASSES},
        "AP": {c: pc[c]["AP"] for c in CLASSES},
        "CD_pred": {c: pc[c]["CD_pred"] for c in CLASSES},
    }
    if results is not None:
        row["frames"] = frames_used(results)
    return row


FRAME_KEYS = ("used", "pointclouds_used", "images_on_lidar_ground", "images_by_ipm",
              "unpaired_pointclouds_used", "unpaired_images_used")


def frames_used(results) -> dict:
    """The frames the maps used, summed over sequences (``irujax.mapping.frame_counts``)."""
    from irujax import mapping

    counts = [mapping.frame_counts(smap) for smap in results]
    out = {k: sum(c[k] for c in counts) for k in ("records", *FRAME_KEYS)}
    out["dropped"] = {k: sum(c["dropped"][k] for c in counts) for k in counts[0]["dropped"]} \
        if counts else {}
    return out


def density_per_band(results) -> dict:
    """Ground points per m² per band from the accumulated BEV counts (cell centroids
    repeated by count), over the band ring ∩ grid ∩ the LiDAR's ±50° FOV, per LiDAR frame
    (the frames whose point cloud went into the grid, summed over the sequences)."""
    from irujax.metrics import bands
    from irujax.metrics.rasterize import Patch
    from irujax.stages import bev

    pts = []
    for smap in results:
        st = smap.result.state
        c, occ = bev.cell_centroids(st, grid=smap.config.grid)
        c, n = np.asarray(c).reshape(-1, 3), np.asarray(st.count).reshape(-1)
        pts.append(np.repeat(c[:, :2], n, axis=0))
    g = results[0].config.grid
    area = bands.SectorArea(patch=Patch(g.center[0], g.center[1], g.nx * g.cell, g.ny * g.cell),
                            azimuth_deg=(-50.0, 50.0))  # fmt: skip
    clouds = sum(smap.read.frames - smap.read.without_points for smap in results)
    d = bands.ground_point_density(pts, area=area, num_frames=max(clouds, 1))
    return {k: v["density_per_m2"] for k, v in d.items()}


def _f(v, p=3):
    return "-" if v is None else f"{v:.{p}f}"


def shipped_names(camera_arch: str, bev_arch: str) -> dict[str, str]:
    """Table 2's network name per modality for the shipped pair: the camera row is the camera
    network's architecture, the LiDAR row the BEV network's, the fusion row both ("camera +
    bev" when they differ; the paper's rows pair equal architectures only)."""
    both = camera_arch if camera_arch == bev_arch else f"{camera_arch} + {bev_arch}"
    return {"camera": camera_arch, "lidar": bev_arch, "fusion": both}


def _frames_cell(r: dict) -> str:
    f = r.get("frames")
    if not f:
        return "-"
    return (f"{f['used']} ({f['pointclouds_used']} / {f['images_on_lidar_ground']} / "
            f"{f['images_by_ipm']}; unpaired {f['unpaired_pointclouds_used']} / "
            f"{f['unpaired_images_used']})")


def markdown(res: dict) -> str:
    P = PAPER
    if res.get("suite") == "independent":
        seqs = ", ".join(f"{name} ({n} frames)" for name, n in zip(res["sequences"],
                                                                   res["frames_per_sequence"]))  # fmt: skip
        out = [f"# irujax benchmark: independent suite\n\nCommand: `{res['command']}`  \n"
               f"Device: {res['device']}  \nRoot: {res['root']}  \nSequences: {seqs}  \n"
               f"Networks: {res['networks']}\n"]  # fmt: skip
    else:
        out = [f"# irujax benchmark\n\nCommand: `{res['command']}`  \nDevice: {res['device']}  \n"
               f"Sequences: {', '.join(res['sequences'])} ({res['frames_simulated']} frames each, "
               f"{res['image_size'][0]}x{res['image_size'][1]} images)  \nNetworks: {res['networks']}\n"]  # fmt: skip
    if "models" in res:
        out.append(f"Default pair replaced: camera {res['models']['camera']}, BEV "
                   f"{res['models']['bev']}\n")
    out.append(f"## Table 1: mIoU per modality ({res['table1_frames']} frames)\n")
    out.append("| modality | mIoU | paper mIoU | IoU div / stop / ped | AP div / stop / ped | CD_pred div / stop / ped (m) | frames used (clouds / images on LiDAR ground / images by IPM; unpaired clouds / images) |")
    out.append("|---|---|---|---|---|---|---|")
    for m, r in res["table1"].items():
        out.append(f"| {m} | {_f(r['mIoU'])} | {_f(P['table1_miou'].get(m))} | "
                   + " / ".join(_f(r["IoU"][c]) for c in CLASSES) + " | "
                   + " / ".join(_f(r["AP"][c]) for c in CLASSES) + " | "
                   + " / ".join(_f(r["CD_pred"][c]) for c in CLASSES) + f" | {_frames_cell(r)} |")  # fmt: skip
    out.append("\nPaper Table 1 mIoU: the per-modality means of its Table 2's ViT-A rows. Frames: "
               "summed over the sequences.\n")
    out.append("## Table 2: per-class IoU, network x modality\n")
    out.append("| modality | network | Ped. | St. | Div. | paper Ped. / St. / Div. |")
    out.append("|---|---|---|---|---|---|")
    for key, r in res["table2"].items():
        m, arch = key.split("/")
        pp = P["table2"].get(m, {}).get(arch.removesuffix(" (shipped)").removesuffix(" (given)"))
        out.append(f"| {m} | {arch} | {_f(r['IoU']['ped_crossing'])} | {_f(r['IoU']['stop_line'])} | "
                   f"{_f(r['IoU']['lane_divider'])} | {' / '.join(_f(v) for v in pp) if pp else '-'} |")  # fmt: skip
    out.append(f"\n## Table 4: fusion mIoU and mapping time vs frames\n")
    out.append("| frames | mIoU | seconds per sequence (median, warm) | paper mIoU | paper seconds |")
    out.append("|---|---|---|---|---|")
    for r in res["table4"]:
        i = P["table4"]["frames"].index(r["frames"]) if r["frames"] in P["table4"]["frames"] else None
        out.append(f"| {r.get('label', r['frames'])} | {_f(r['mIoU'])} | {_f(r['seconds'], 2)} | "
                   f"{_f(P['table4']['mIoU'][i]) if i is not None else '-'} | "
                   f"{_f(P['table4']['seconds'][i]) if i is not None else '-'} |")  # fmt: skip
    out.append("\nTime: `irujax.mapping.map_sequence` from files (decode, networks, dense path, "
               "vectorization; no export), after a warm-up run that compiled every program.\n")
    out.append("## Table 5: density and fusion mIoU per distance band\n")
    out.append("| band (m) | density 1 frame (pts/m²) | density " + f"{res['table1_frames']}"
               + " frames (per frame) | paper density | mIoU | paper mIoU |")  # fmt: skip
    out.append("|---|---|---|---|---|---|")
    for k, band in enumerate(P["table5"]["bands"]):
        t5 = res["table5"]
        out.append(f"| {band} | {_f(t5['density_1'].get(band), 1)} | {_f(t5['density_n'].get(band), 1)} | "
                   f"{P['table5']['density'][k]} | {_f(t5['miou'].get(band))} | {P['table5']['mIoU'][k]} |")  # fmt: skip
    out.append("\n## Ablations\n")
    out.append("| variant | mIoU | IoU div / stop / ped | AP div / stop / ped |")
    out.append("|---|---|---|---|")
    for name, r in res["ablations"].items():
        out.append(f"| {name} | {_f(r['mIoU'])} | " + " / ".join(_f(r["IoU"][c]) for c in CLASSES)
                   + " | " + " / ".join(_f(r["AP"][c]) for c in CLASSES) + " |")  # fmt: skip
    out.append(f"\nTotal benchmark time: {res['seconds_total']:.0f} s.\n\n{PAPER['note']}\n")
    return "\n".join(out)


def plots(res: dict, out: Path) -> None:
    import io as _io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from irujax import atomic

    fig, ax = plt.subplots(1, 3, figsize=(14, 4), dpi=100)
    t4 = res["table4"]
    ax[0].plot([r["frames"] for r in t4], [r["mIoU"] for r in t4], "o-", label="irujax")
    ax[0].plot(PAPER["table4"]["frames"], PAPER["table4"]["mIoU"], "^--", label="paper")
    ax[0].set(xlabel="frames", ylabel="fusion mIoU", ylim=(0, 1), title="Table 4: mIoU vs frames")
    ax[0].legend()
    ax[1].plot([r["frames"] for r in t4], [r["seconds"] for r in t4], "o-", label="irujax")
    ax[1].plot(PAPER["table4"]["frames"], PAPER["table4"]["seconds"], "^--", label="paper (RTX 3090)")
    ax[1].set(xlabel="frames", ylabel="seconds per sequence", yscale="log", title=res["device"][:60])
    ax[1].legend()
    bands = PAPER["table5"]["bands"]
    x = np.arange(len(bands))
    t5 = res["table5"]
    ax[2].bar(x - 0.2, [t5["miou"].get(b) or 0 for b in bands], 0.4, label="irujax mIoU")
    ax[2].bar(x + 0.2, PAPER["table5"]["mIoU"], 0.4, label="paper mIoU")
    ax[2].set_xticks(x, bands)
    ax[2].set(xlabel="distance band (m)", ylim=(0, 1), title="Table 5: mIoU per band")
    ax[2].legend()
    fig.tight_layout()
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    atomic.write_bytes(out / "benchmark.png", buf.getvalue())


def tables(runner, nets, archs, *, table1_frames, table4_frames, pairs_only=None,
           base=None, default_tag: str = "shipped") -> dict:  # fmt: skip
    """Tables 1, 2, 4, 5 and the ablations of one suite.

    Args:
      runner: maps the suite's sequences.
      nets: the networks by name (``"default"``: the shipped pair).
      archs: the names in ``nets`` that Table 2 compares.
      table1_frames: ``max_frames`` of Tables 1, 2, 5 and the ablations (None: all).
      table4_frames: Table 4's ``max_frames`` values (None: all).
      pairs_only: a runner of the same sequences opened with their unpaired frames dropped,
        for the "pairs only" ablations (None: no such ablation).
      base: the config every run starts from (default ``PipelineConfig()``).
      default_tag: how Table 2 marks the ``"default"`` pair: ``"shipped"``, or ``"given"``
        when ``--camera-model`` / ``--bev-model`` replaced a shipped network.
    """
    from irujax.pipeline import PipelineConfig
    from irujax.segment import CameraParams

    base = base or PipelineConfig()
    cfg = dataclasses.replace(base, max_frames=table1_frames)
    table1 = {}
    for m in ("camera", "lidar", "fusion"):
        print(f"table 1: {m}", flush=True)
        ev, _, results = runner.run(dataclasses.replace(cfg, modality=m))
        table1[m] = _row(ev, results)
        if m == "fusion":
            results_n, ev_fusion = results, ev
    table2 = {}
    shipped = shipped_names(nets["default"].camera.meta.get("architecture", "default"),
                            nets["default"].bev.meta.get("architecture", "default"))
    for m in ("camera", "lidar", "fusion"):
        table2[f"{m}/{shipped[m]} ({default_tag})"] = table1[m]
        for arch in archs:
            print(f"table 2: {m} {arch}", flush=True)
            ev, _, results = runner.run(dataclasses.replace(cfg, modality=m), arch)
            table2[f"{m}/{arch}"] = _row(ev, results)
    table4, results_1 = [], None
    for F in table4_frames:
        print(f"table 4: {F or 'all'} frames", flush=True)
        ev, secs, res_f = runner.run(dataclasses.replace(base, max_frames=F), timed=True)
        row = {"frames": F if F is not None else max(s.result.frames_used for s in res_f),
               "mIoU": ev["mean"]["mIoU"], "seconds": statistics.median(secs),
               "IoU": _row(ev)["IoU"], "frames_used": frames_used(res_f)}  # fmt: skip
        if F is None:
            row["label"] = f"all ({row['frames']})"
        table4.append(row)
        if F == 1:
            results_1 = res_f
    table5 = {
        "density_1": density_per_band(results_1) if results_1 is not None else {},
        "density_n": density_per_band(results_n),
        "miou": {k: v["mIoU"] for k, v in ev_fusion["distance_bands"].items()},
    }
    ablations = {"fusion (default: LiDAR-gated union of points)": table1["fusion"]}
    print("ablations", flush=True)
    gate_off = dataclasses.replace(cfg, camera=CameraParams(min_intensity_contrast=0.0))
    ev, _, results = runner.run(gate_off)
    ablations["fusion, plain union (the paper's fusion; gate off)"] = _row(ev, results)
    ev, _, results = runner.run(dataclasses.replace(cfg, fusion_method="vectors"))
    ablations["fusion, vector-level (union of vector maps)"] = _row(ev, results)
    if pairs_only is not None:
        for m in ("lidar", "fusion"):
            ev, _, results = pairs_only.run(dataclasses.replace(cfg, modality=m))
            ablations[f"{m}, pairs only (unpaired frames dropped, as before)"] = _row(ev, results)
    return {"table1": table1, "table2": table2, "table4": table4, "table5": table5,
            "ablations": ablations}  # fmt: skip


def pairs_only_sequences(seqs):
    """The same sequences opened with their unpaired frames dropped (``unpaired="drop"``)."""
    from irujax import io

    out = []
    for s in seqs:
        same = [q for q in io.open_dataset(s.side_root, missing_sensor_files="skip",
                                           unpaired="drop")
                if q.sequence_id == s.sequence_id]  # fmt: skip
        out.append(same[0])
    return out


def _has_unpaired(seqs) -> bool:
    from irujax.io.pairing import unpaired_sensor

    return any(unpaired_sensor(r) is not None for s in seqs for r in s.records)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m eval.benchmark", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--suite", choices=SUITES, default="benchmark",
                    help="benchmark: the simulated intersections (default); independent: the "
                         "scenes under --root")  # fmt: skip
    ap.add_argument("--root", type=Path, default=None,
                    help="--suite independent: folder of SPD scenes with maps/*.json "
                         "(default tests/data/independent/)")  # fmt: skip
    ap.add_argument("--quick", action="store_true", help="2 scenes, 20 frames, 960x540 images")
    ap.add_argument("--data", type=Path, default=None, help="datasets (simulated here if missing)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder (default results/benchmark, results/independent)")  # fmt: skip
    ap.add_argument("--scenes", default=None, help="comma-separated benchmark scene names")
    ap.add_argument("--frames", type=int, default=None, help="frames simulated per scene")
    ap.add_argument("--image-size", default=None, metavar="WxH")
    ap.add_argument("--checkpoints", type=Path, default=None,
                    help="directory with <arch>_camera / <arch>_bev checkpoints for Table 2")  # fmt: skip
    ap.add_argument("--camera-model", default="default",
                    help="camera checkpoint directory mapped as the default pair's camera "
                         "network (default: the shipped one)")  # fmt: skip
    ap.add_argument("--bev-model", default="default",
                    help="BEV checkpoint directory mapped as the default pair's BEV network "
                         "(default: the shipped one)")  # fmt: skip
    ap.add_argument("--no-simulate", action="store_true",
                    help="use the datasets in --data as they are (e.g. real SPD data)")  # fmt: skip
    ap.add_argument("--force", action="store_true", help="replace an existing --out")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s",
                        force=True)

    from irujax import atomic, mapping, runtime
    from irujax.commands.simulate import parse_image_size
    from irujax.errors import ConfigError, IrujaxError
    from irujax.pipeline import PipelineConfig
    from irujax.profiling import device_description
    from irujax.sim.suite import BENCHMARK

    t0 = time.perf_counter()
    independent = args.suite == "independent"
    out = args.out or Path("results/independent" if independent else "results/benchmark")
    try:
        if independent:
            given = [f for f, v in (("--quick", args.quick), ("--data", args.data),
                                    ("--scenes", args.scenes), ("--frames", args.frames),
                                    ("--image-size", args.image_size),
                                    ("--no-simulate", args.no_simulate)) if v]  # fmt: skip
            if given:
                raise ConfigError("applies to --suite benchmark only (the independent suite "
                                  "maps the scenes under --root as they are)", field=given[0])  # fmt: skip
        elif args.root is not None:
            raise ConfigError("applies to --suite independent only", field="--root")
        if independent:
            root = args.root or DEFAULT_INDEPENDENT_ROOT
            seqs = independent_sequences(root)
        else:
            scenes = args.scenes.split(",") if args.scenes else list(BENCHMARK)
            frames = args.frames or (20 if args.quick else 100)
            if args.quick and not args.scenes:
                scenes = scenes[:2]
            data = args.data or (Path.home() / ".cache" / "irujax" / ("benchmark-quick" if args.quick else "benchmark"))
            w, h = parse_image_size(args.image_size or ("960x540" if args.quick else "1920x1080"))
        with atomic.output_directory(out, force=args.force) as tmp:
            runtime.enable_compilation_cache()
            if not independent:
                names = None
                if not args.no_simulate:
                    ensure_sequences(data, scenes, frames, (w, h))
                    names = scenes
                seqs = open_sequences(data, names)
                if not seqs:
                    raise IrujaxError("no sequence with a ground-truth map", path=data, field="--data")
            n_usable = [len(mapping.usable_records(s, "fusion")) for s in seqs]
            n_max = min(n_usable)
            base = PipelineConfig()
            nets = {"default": mapping.Networks(
                mapping.load_network(args.camera_model, "camera"),
                mapping.load_network(args.bev_model, "bev"))}  # fmt: skip
            given = (args.camera_model, args.bev_model) != ("default", "default")
            archs = []
            if args.checkpoints is not None:
                for cam in sorted(args.checkpoints.glob("*_camera")):
                    arch = cam.name[: -len("_camera")]
                    bevp = args.checkpoints / f"{arch}_bev"
                    if bevp.is_dir():
                        nets[arch] = mapping.Networks(mapping.load_network(cam, "camera"),
                                                      mapping.load_network(bevp, "bev"))  # fmt: skip
                        archs.append(arch)
            pairs_only = Runner(pairs_only_sequences(seqs), nets) if _has_unpaired(seqs) else None
            if independent:
                f1 = None
                table4_frames = [f for f in (1, 10, 20) if f < max(n_usable)] + [None]
            else:
                f1 = min(50, n_max)
                table4_frames = [f for f in (1, 10, 20, 50, 100) if f <= n_max]
            res = {
                "suite": args.suite,
                "command": "python -m eval.benchmark " + " ".join(argv if argv is not None else sys.argv[1:]),
                "device": device_description(),
                "sequences": [f"{s.intersection}/{s.sequence_id}" for s in seqs],
                "networks": {k: (v.camera.meta.get("architecture"), v.bev.meta.get("architecture"))
                             for k, v in nets.items()},  # fmt: skip
                "table1_frames": f1 if f1 is not None else "all",
            }
            if independent:
                res["root"] = str(root)
                res["frames_per_sequence"] = n_usable
            else:
                res["frames_simulated"] = n_max
                res["image_size"] = [w, h]
            if given:
                res["models"] = {"camera": str(args.camera_model), "bev": str(args.bev_model)}
            res.update(tables(Runner(seqs, nets), nets, archs, table1_frames=f1,
                              table4_frames=table4_frames, pairs_only=pairs_only,
                              default_tag="given" if given else "shipped"))
            res["paper"] = PAPER
            res["seconds_total"] = time.perf_counter() - t0
            atomic.write_json(tmp / "benchmark.json", res)
            atomic.write_text(tmp / "benchmark.md", markdown(res))
            plots(res, tmp)
    except IrujaxError as e:
        print(f"eval.benchmark: error: {e}", file=sys.stderr)
        return 2
    print(markdown(res))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
