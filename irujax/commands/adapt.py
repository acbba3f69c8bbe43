"""Fine-tune the camera network at one site without labels, from the LiDAR's paint.

Reads the first --frames paired frames of one sequence of DATA_DIR, labels their pixels from
the LiDAR (ground returns much brighter than the asphalt of their range ring are paint, of
the class the BEV network gives their grid cell; asphalt-level returns are background;
returns above the ground mask what they cover; everything else is ignored), fine-tunes the
camera network on them (train/'s step: AdamW, the training losses, augmentation) and writes
MODEL_DIR, a checkpoint directory that 'irujax map --camera-model MODEL_DIR' takes, with
MODEL_CARD.md and meta.json saying the site, the frames, the steps and the cross-modal
agreement (irujax.agreement) before and after.

The train state is saved in --workdir (default: .MODEL_DIR.adapt next to MODEL_DIR) every
--checkpoint-every steps and when --time-budget runs out; --resume continues from it and
ends where an uninterrupted run would. --camera is the only branch adapted so far: --bev and
--both are refused.

examples:
  irujax adapt sim/yizhuang-a --out models/yizhuang-a --time-budget 600
  irujax map sim/yizhuang-a --out maps/a --camera-model models/yizhuang-a
"""

import argparse
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", type=Path, help="dataset root or infrastructure-side folder")
    p.add_argument("--out", type=Path, required=True, help="the adapted checkpoint directory")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--camera", dest="branch", action="store_const", const="camera",
                   help="adapt the camera network (default)")  # fmt: skip
    g.add_argument("--bev", dest="branch", action="store_const", const="bev",
                   help="adapt the BEV network (not available yet)")  # fmt: skip
    g.add_argument("--both", dest="branch", action="store_const", const="both",
                   help="adapt both (not available yet)")  # fmt: skip
    p.set_defaults(branch="camera")
    p.add_argument("--sequence", default=None, help="the site's sequence (default: the first)")
    p.add_argument("--frames", type=int, default=20, help="paired frames used (default 20)")
    p.add_argument("--steps", type=int, default=300, help="optimizer steps (default 300)")
    p.add_argument("--time-budget", type=float, default=None, metavar="S",
                   help="stop training after S seconds (the state is saved; --resume goes on)")
    p.add_argument("--batch-size", type=int, default=4, help="frames per step (default 4)")
    p.add_argument("--lr", type=float, default=5e-5, help="learning rate (default 5e-5)")
    p.add_argument("--paint-weight", type=float, default=1.0,
                   help="cross-entropy weight of paint pixels relative to the network's own "
                        "training (default 1)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="data order and augmentation seed")
    p.add_argument("--checkpoint-every", type=int, default=50,
                   help="save the train state every N steps (default 50)")
    p.add_argument("--camera-model", default="default",
                   help="the network to start from: checkpoint directory or 'default'")
    p.add_argument("--bev-model", default="default",
                   help="the BEV network that classes the LiDAR's paint: directory or 'default'")
    p.add_argument("--workdir", type=Path, default=None, help="where the train state is kept")
    p.add_argument("--resume", action="store_true", help="continue the run in --workdir")
    p.add_argument("--device", choices=("cpu", "gpu"), default=None,
                   help="JAX device (default: JAX's default)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing MODEL_DIR")


def run(args: argparse.Namespace) -> int:
    from irujax import adapt, atomic, mapping
    from irujax.commands.map import open_sequences, setup_runtime
    from irujax.errors import ConfigError, OutputExistsError

    if args.branch != "camera":
        raise ConfigError("only the camera network can be adapted so far; use --camera",
                          field=f"--{args.branch}")  # fmt: skip
    for name in ("frames", "steps", "batch_size", "checkpoint_every"):
        if getattr(args, name) < 1:
            raise ConfigError(f"must be >= 1, got {getattr(args, name)}",
                              field="--" + name.replace("_", "-"))  # fmt: skip
    if not args.paint_weight > 0:
        raise ConfigError(f"must be > 0, got {args.paint_weight}", field="--paint-weight")
    if not args.lr > 0:
        raise ConfigError(f"must be > 0, got {args.lr}", field="--lr")
    if args.time_budget is not None and not args.time_budget > 0:
        raise ConfigError(f"must be > 0, got {args.time_budget}", field="--time-budget")
    atomic.check_writable(args.out)
    root, seqs = open_sequences(args.data_dir, args.sequence, 50.0, "drop")
    seq = seqs[0]
    inputs = [args.data_dir] + [Path(m) for m in (args.camera_model, args.bev_model)
                                if m != mapping.DEFAULT_MODEL]  # fmt: skip
    atomic.check_outside_inputs(args.out, roots=[root, args.data_dir], inputs=inputs)
    out_abs = Path(os.path.realpath(args.out.absolute()))
    workdir = args.workdir or out_abs.parent / f".{out_abs.name}.adapt"
    if (workdir / "config.json").exists() and not args.resume:
        raise OutputExistsError("holds an adaptation run; continue it with --resume or remove "
                                "it", path=workdir, field="--workdir")  # fmt: skip
    if args.out.exists() and any(args.out.iterdir()) and not args.force:
        raise OutputExistsError("exists and is not empty (use --force)", path=args.out,
                                field="--out")  # fmt: skip
    setup_runtime(args.device)
    command = getattr(args, "command_line", "irujax adapt")
    tuned, new_meta = adapt.adapt_site(
        seq, args.data_dir, camera_model=args.camera_model, bev_model=args.bev_model,
        frames=args.frames, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
        paint_weight=args.paint_weight, seed=args.seed, checkpoint_every=args.checkpoint_every,
        time_budget=args.time_budget, workdir=workdir, resume=args.resume, command=command,
        on_step=progress_printer(args.quiet))
    with atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        adapt.write_checkpoint(Path(tmp), tuned, new_meta)
    if not args.quiet:
        print(adapt.describe(new_meta))
        print(f"wrote {args.out}")
    return 0


def progress_printer(quiet: bool):
    """``on_step`` for ``irujax.adapt.adapt_site``: stops on a signal, prints every 10th
    step's loss unless ``quiet``."""
    from irujax import atomic

    def on_step(step: int, steps: int, terms) -> None:
        atomic.raise_if_interrupted()
        if step % 10 == 0 and not quiet:
            print(f"  step {step}/{steps}: loss {float(terms['loss']):.4f}", flush=True)

    return on_step
