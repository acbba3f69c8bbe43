"""Train one of irujax's segmentation networks on simulator samples.

Examples:
  # the camera default (PIDNet), from its config file
  python -m train.segnet --config train/configs/camera_default.py --workdir runs/camera
  # a ViT-Adapter on BEV images, paper-sized inputs, more steps, on every visible device
  python -m train.segnet --model vit_adapter --modality bev --steps 20000 --workdir runs/bev_vit
  # override any config field
  python -m train.segnet --model unet --modality camera --set unet.base=12 \\
      --set data.image_height=512 --set lr=3e-4 --workdir runs/unet512
  # continue an interrupted run (same result as if it had not stopped)
  python -m train.segnet --workdir runs/camera --resume
  # make the samples ahead of training (several such processes may share one cache)
  python -m train.segnet --config train/configs/bev_default.py --workdir runs/bev --data-only

Precedence: the config file's ``get_config()`` (or the defaults), then --model / --modality /
--steps / --batch-size / --seed, then each --set in order. With --resume and no other
option, the workdir's config.json is used; any option given must leave it unchanged.
Output: <workdir>/model (load it with ``irujax.models.load``), MODEL_CARD.md inside it,
metrics.jsonl, checkpoints/.
"""

import argparse
import importlib.util
import json
import logging
import shlex
import sys
import time
from pathlib import Path

from irujax import config as cfglib
from irujax.errors import ConfigError, IrujaxError, MissingDataError

PROG = "python -m train.segnet"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", choices=["unet", "pidnet", "vit_adapter"])
    p.add_argument("--modality", choices=["camera", "bev"])
    p.add_argument("--config", help="a train/configs/*.py file with get_config()")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field (dotted path), repeatable")
    p.add_argument("--workdir", required=True, help="run directory")
    p.add_argument("--steps", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --workdir from its latest checkpoint")
    p.add_argument("--stop-at", type=int, metavar="STEP",
                   help="stop after this step (a checkpoint is saved; --resume continues)")
    p.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop with a checkpoint once this much wall time has passed")
    p.add_argument("--time-budget", type=float, metavar="SECONDS",
                   help="finish within this wall time: the step count is lowered to what fits "
                        "(measured after the data is loaded; the schedule follows it)")
    p.add_argument("--export-now", action="store_true",
                   help="with --resume: export the latest checkpoint's network as the run's "
                        "model/ now, without training further (a run ended early)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--data-only", action="store_true",
                   help="generate the missing training and validation samples into the cache "
                        "and exit (processes sharing a cache directory split the shards)")
    return p


def load_config_file(path: str):
    """``get_config()`` of a Python config file."""
    from irujax.training.config import SegNetConfig

    file = Path(path)
    if not file.is_file():
        raise MissingDataError("no such config file", path=file, field="--config")
    spec = importlib.util.spec_from_file_location(f"_segnet_config_{file.stem}", file)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        raise ConfigError(f"cannot import: {e}", path=file, field="--config") from None
    if not hasattr(module, "get_config"):
        raise ConfigError("has no get_config()", path=file, field="--config")
    cfg = module.get_config()
    if not isinstance(cfg, SegNetConfig):
        raise ConfigError(f"get_config() returned a {type(cfg).__name__}, not a SegNetConfig",
                          path=file, field="--config")
    return cfg


def resolve_config(args):
    """The run's ``SegNetConfig`` from the parsed arguments (see the module docstring)."""
    import dataclasses

    from irujax.training.config import SegNetConfig

    cfg_path = Path(args.workdir) / "config.json"
    if args.config:
        cfg = load_config_file(args.config)
    elif args.resume and cfg_path.is_file():
        cfg = cfglib.from_dict(SegNetConfig, json.loads(cfg_path.read_text()),
                               where=str(cfg_path))
    else:
        cfg = SegNetConfig()
    flags = {"model": args.model, "modality": args.modality, "steps": args.steps,
             "batch_size": args.batch_size, "seed": args.seed}
    try:
        cfg = dataclasses.replace(cfg, **{k: v for k, v in flags.items() if v is not None})
    except ValueError as e:
        raise ConfigError(str(e)) from None
    return cfglib.apply_overrides(cfg, args.set)


def main(argv: list[str] | None = None) -> int:
    """Parses ``argv`` and trains; returns the exit code (0 done or stopped as asked, 2 user
    error, 130 interrupted)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s",
                        force=True)
    for noisy in ("jax", "absl", "orbax", "flax", "etils"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    try:
        cfg = resolve_config(args)
        from tqdm import tqdm

        from train.trainer import train_and_evaluate

        bar = None
        t_first = [None, 0]

        def on_step(step, metrics):
            nonlocal bar
            if args.no_progress:
                return
            if bar is None:
                bar = tqdm(total=cfg.steps, initial=step - 1, desc="train", unit="step",
                           dynamic_ncols=True)
            bar.update(1)
            if t_first[0] is None:  # throughput leaves the first (compiling) step out
                t_first[0], t_first[1] = time.time(), step
            elif metrics is not None:
                rate = (step - t_first[1]) * cfg.batch_size / (time.time() - t_first[0])
                bar.set_postfix(loss=f"{metrics['loss']:.4f}", img_s=f"{rate:.2f}")

        def on_data(split, done, total):
            logging.getLogger(PROG).info("%s samples: shard %d/%d", split, done, total)

        if args.data_only:
            from train import data

            cache = cfg.data.cache_dir or str(Path(args.workdir) / "cache")
            for split in ("val", "train"):  # the few validation shards first
                paths = data.prepare_split(cfg, split, cache,
                                           progress=lambda d, t, s=split: on_data(s, d, t))
                print(f"{split}: {len(paths)} shards in {cache}")
            return 0
        command = " ".join([PROG, *(shlex.quote(a) for a in argv)])
        summary = train_and_evaluate(cfg, args.workdir, resume=args.resume,
                                     stop_at=args.stop_at, time_limit_s=args.time_limit,
                                     time_budget_s=args.time_budget,
                                     command=command, on_step=on_step, on_data=on_data,
                                     export_now=args.export_now)
        if bar is not None:
            bar.close()
    except IrujaxError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted (resume with --resume from the last checkpoint)",
              file=sys.stderr)
        return 130
    if "model_dir" in summary:  # finished, or exported early (--export-now)
        miou = summary["val"]["miou"]
        shown = "n/a" if miou is None else f"{miou:.3f}"
        print(f"done: step {summary['step']}, validation mIoU {shown}, model in "
              f"{summary['model_dir']}")
    else:
        print(f"stopped at step {summary['step']}; continue with --resume")
    return 0


if __name__ == "__main__":
    sys.exit(main())
