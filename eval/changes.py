"""Precision and recall of ``irujax diff`` over simulated before / after pairs.

    python -m eval.changes                                   # 20 scenes x 4 changes + remaps
    python -m eval.changes --scenes 3 --frames 10 --image-size 320x180   # minutes on a CPU
    python -m eval.changes --scenes 3 --set paint.enabled=false   # a pipeline override (--set)

For each scene seed (``--seed0`` onwards; a seed whose near approach has nothing a change can
touch is skipped and counted), the before sequence (``--frames`` frames) is simulated, mapped
in this process exactly as ``irujax map`` maps it (``mapping.map_sequence`` +
``mapping.write_outputs``: ``map.geojson`` + ``coverage.npz``) and compared with:

- one after sequence per simulated change (``irujax.sim.edits.CHANGES``: repaint,
  remove-crossing, move-stop-line, add-lane; the same rig, traffic redrawn, ``--frames``
  frames): the truth is one change of kind ``MAP_CHANGE[kind]`` at a known place;
- the unchanged intersection remapped on another day: traffic redrawn with 3, 10 and 50
  frames (``--remap-frames``), with heavy traffic (``busy = 1``: occlusion) and in bad
  weather (overcast, haze, a wet road: ``edits.bad_weather``); the truth is no change.

Scoring (confident changes only, ``Change.confident``): a confident change of the truth's kind
whose old or new element lies within ``--near-m`` (3 m, centroid to the changed marking's
centroid) of the changed marking is a true positive; every other confident change is a false
positive of its kind. Per kind, recall = found / simulated changes of that kind, precision =
true / confident changes of that kind (over every pair). ``detectable`` counts the changes
whose marking the maps hold (the before map has the old marking, the after map the new one,
within ``--near-m`` and of its class): a change to a marking the mapper never recovers
cannot be found by comparing maps, and recall over the detectable ones says how well the
diff does with what it was given.

Results: JSON (``--out``) with every pair's confident changes, and a Markdown table on stdout.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _centroid(points) -> np.ndarray:
    return np.asarray(points, float)[:, :2].mean(axis=0)


def _near(e_xy, truth: dict | None, near_m: float) -> bool:
    if truth is None:
        return False
    return float(np.linalg.norm(_centroid(e_xy) - _centroid(truth["points"]))) <= near_m


def _holds(vmap, truth: dict | None, near_m: float) -> bool:
    """Whether ``vmap`` has an element of the truth's class near the changed marking."""
    from irujax.types import CLASS_NAMES

    if truth is None:
        return True
    return any(CLASS_NAMES[e.cls] == truth["class"] and _near(e.xy, truth, near_m)
               for e in vmap.elements)  # fmt: skip


def _matches(ch, old, new, truth, near_m: float) -> bool:
    if ch.candidate != truth.map_change:
        return False
    if ch.old_index is not None and (_near(old.elements[ch.old_index].xy, truth.before, near_m)
                                     or _near(old.elements[ch.old_index].xy, truth.after, near_m)):
        return True
    return ch.new_index is not None and (_near(new.elements[ch.new_index].xy, truth.after, near_m)
                                         or _near(new.elements[ch.new_index].xy, truth.before,
                                                  near_m))  # fmt: skip


class Mapper:
    """Simulates, writes and maps scenes in this process (compiled programs are reused)."""

    def __init__(self, root: Path, image_size: tuple[int, int], cfg=None):
        from irujax import mapping, pipeline

        self.root = root
        self.image_size = image_size
        self.cfg = pipeline.PipelineConfig() if cfg is None else cfg
        self.nets = mapping.load_networks(self.cfg)
        self.seconds = {"simulate": 0.0, "map": 0.0, "diff": 0.0}

    def map_scene(self, scene, name: str):
        """(map, coverage) of ``scene`` simulated into ``root/name`` and mapped."""
        from irujax import evidence, io, mapping
        from irujax.export import read_map
        from irujax.sim.sequence import simulate_sequence

        t0 = time.perf_counter()
        data = self.root / name / "data"
        simulate_sequence(data, scene)
        t1 = time.perf_counter()
        (seq,) = io.open_dataset(data)
        smap = mapping.map_sequence(seq, self.cfg, self.nets)
        out = self.root / name / "map"
        mapping.write_outputs(out, smap, pictures=False, evaluate=False)
        self.seconds["simulate"] += t1 - t0
        self.seconds["map"] += time.perf_counter() - t1
        return read_map(out / "map.geojson"), evidence.read_coverage(out / evidence.COVERAGE_NAME)


def run(args) -> dict:
    from irujax import changes
    from irujax.sim import edits
    from irujax.sim.scene import make_scene

    root = Path(tempfile.mkdtemp(prefix="irujax-changes-")) if args.work is None else args.work
    root.mkdir(parents=True, exist_ok=True)
    m = Mapper(root, args.image_size, args.cfg)
    params = changes.DiffParams()
    pairs: list[dict] = []
    skipped: list[int] = []
    seed, done = args.seed0, 0
    while done < args.scenes:
        before = make_scene(seed, frames=args.frames, image_size=args.image_size)
        if not all(edits.candidates(before, k) for k in args.kinds):
            skipped.append(seed)
            seed += 1
            continue
        old, old_cov = m.map_scene(before, f"{seed}/before")
        rng = np.random.default_rng([seed, 25])
        variants = [(k, *edits.change_scene(before, k, rng)) for k in args.kinds]
        for n in args.remap_frames:
            variants.append((f"remap-{n}", edits.retraffic(before, rng, frames=n), None))
        if args.occlusion:
            variants.append(("busy", edits.retraffic(before, rng, busy=1.0), None))
        if args.weather:
            variants.append(("weather", edits.bad_weather(edits.retraffic(before, rng), rng), None))
        for name, after, truth in variants:
            new, new_cov = m.map_scene(after, f"{seed}/{name}")
            t = time.perf_counter()
            d = changes.diff_maps(old, new, params=params, old_coverage=old_cov,
                                  new_coverage=new_cov)  # fmt: skip
            m.seconds["diff"] += time.perf_counter() - t
            conf = d.confident_changes()
            rec = {"seed": seed, "pair": name, "truth": None if truth is None else truth.to_dict(),
                   "counts": d.counts(), "confident": [c.to_dict() for c in conf],
                   "found": False, "detectable": None, "false": 0}  # fmt: skip
            if truth is not None:
                rec["detectable"] = bool(_holds(old, truth.before, args.near_m)
                                         and _holds(new, truth.after, args.near_m))
                hits = [c for c in conf if _matches(c, old, new, truth, args.near_m)]
                rec["found"] = bool(hits)
                rec["false_by_kind"] = _by_kind([c for c in conf if c not in hits[:1]])
            else:
                rec["false_by_kind"] = _by_kind(conf)
            rec["false"] = sum(rec["false_by_kind"].values())
            pairs.append(rec)
            print(f"seed {seed} {name:<16} confident {len(conf)} "
                  + (f"found {rec['found']} detectable {rec['detectable']}" if truth else "")
                  + f" false {rec['false']}", file=sys.stderr, flush=True)  # fmt: skip
        done += 1
        seed += 1
    return {"command": " ".join(sys.argv), "frames": args.frames,
            "image_size": list(args.image_size), "scenes": args.scenes,
            "skipped_seeds": skipped, "near_m": args.near_m, "params": params.to_dict(),
            "config_overrides": list(args.set),
            "seconds": {k: round(v, 1) for k, v in m.seconds.items()},
            "summary": summarize(pairs), "pairs": pairs}  # fmt: skip


def _by_kind(chs) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in chs:
        out[c.candidate] = out.get(c.candidate, 0) + 1
    return out


def summarize(pairs: list[dict]) -> dict:
    """Per kind: simulated, found, detectable, found among detectable, false positives,
    precision and recall; per unchanged variant: pairs and pairs with a confident change."""
    from irujax.changes import CHANGE_KINDS

    out: dict = {"kinds": {}, "unchanged": {}}
    false = {k: sum(p["false_by_kind"].get(k, 0) for p in pairs) for k in CHANGE_KINDS}
    for k in CHANGE_KINDS:
        ps = [p for p in pairs if p["truth"] is not None and p["truth"]["map_change"] == k]
        tp = sum(p["found"] for p in ps)
        det = [p for p in ps if p["detectable"]]
        out["kinds"][k] = {
            "simulated": len(ps), "found": tp, "false_positives": false[k],
            "recall": tp / len(ps) if ps else None,
            "precision": tp / (tp + false[k]) if tp + false[k] else None,
            "detectable": len(det), "found_detectable": sum(p["found"] for p in det),
            "recall_detectable": (sum(p["found"] for p in det) / len(det)) if det else None,
        }  # fmt: skip
    for p in pairs:
        if p["truth"] is None:
            u = out["unchanged"].setdefault(p["pair"], {"pairs": 0, "with_confident_change": 0,
                                                        "confident_changes": 0})
            u["pairs"] += 1
            u["with_confident_change"] += bool(p["confident"])
            u["confident_changes"] += len(p["confident"])
    return out


def markdown(result: dict) -> str:
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    lines = ["| change | simulated | found | recall | false positives | precision | detectable "
             "| recall (detectable) |", "|---|---|---|---|---|---|---|---|"]
    for k, r in result["summary"]["kinds"].items():
        lines.append(f"| {k} | {r['simulated']} | {r['found']} | {f(r['recall'])} | "
                     f"{r['false_positives']} | {f(r['precision'])} | {r['detectable']} | "
                     f"{f(r['recall_detectable'])} |")  # fmt: skip
    lines += ["", "| unchanged remap | pairs | pairs with a confident change | confident changes |",
              "|---|---|---|---|"]
    for k, r in result["summary"]["unchanged"].items():
        lines.append(f"| {k} | {r['pairs']} | {r['with_confident_change']} | "
                     f"{r['confident_changes']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    from irujax.commands.simulate import parse_image_size
    from irujax.sim.edits import CHANGES

    p = argparse.ArgumentParser(prog="python -m eval.changes", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", type=int, default=20, help="scenes (default 20)")
    p.add_argument("--seed0", type=int, default=7, help="first scene seed (default 7)")
    p.add_argument("--frames", type=int, default=10, help="frames of before / after (default 10)")
    p.add_argument("--remap-frames", default="3,10,50",
                   help="frame counts of the unchanged remaps (default 3,10,50; '' for none)")
    p.add_argument("--image-size", default="480x270", type=parse_image_size, metavar="WxH")
    p.add_argument("--kinds", default=",".join(CHANGES), help="simulated changes")
    p.add_argument("--no-occlusion", dest="occlusion", action="store_false")
    p.add_argument("--no-weather", dest="weather", action="store_false")
    p.add_argument("--near-m", type=float, default=3.0)
    p.add_argument("--work", type=Path, default=None, help="keep the sequences and maps here")
    p.add_argument("--out", type=Path, default=Path("eval/results/cpu/changes.json"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a pipeline config override for every map, as irujax map --set "
                        "(repeatable; e.g. paint.enabled=false)")
    args = p.parse_args(argv)
    from irujax.config import apply_overrides
    from irujax.errors import ConfigError
    from irujax.pipeline import PipelineConfig

    try:  # the pipeline config of every map (--set), checked before any work
        args.cfg = apply_overrides(PipelineConfig(), args.set)
    except ConfigError as e:
        p.error(f"--set: {e}")
    args.kinds = [k for k in args.kinds.split(",") if k]
    bad = [k for k in args.kinds if k not in CHANGES]
    if bad:
        p.error(f"--kinds: unknown {bad}; known: {', '.join(CHANGES)}")
    args.remap_frames = [int(v) for v in args.remap_frames.split(",") if v]
    from irujax import runtime

    runtime.enable_compilation_cache()
    result = run(args)
    from irujax import atomic

    atomic.write_json(args.out, result)
    print(markdown(result))
    print(f"seconds: {result['seconds']}; skipped seeds: {result['skipped_seeds']}; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
