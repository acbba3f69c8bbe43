"""Assemble trained segmentation networks into one ensemble checkpoint.

Examples:
  # the shipped BEV network: the intensity U-Net and the ring-contrast U-Net
  python -m train.ensemble --member runs/bev/model --member runs/bev_rc/model \\
      --out runs/bev_ensemble
  irujax map DATA --out OUT --bev-model runs/bev_ensemble

The members must be networks of the same modality, classes and input size (BEV: the same
grid), none an ensemble itself. The ensemble reads the members' inputs concatenated in the
order given (a BEV ensemble's ``bev_input`` is their kinds joined by ``+``) and gives the mean
of their class probabilities (``irujax.models.ensemble``). Its meta.json keeps every member's
meta.json under ``member_meta``; MODEL_CARD.md holds the members' cards. Weights are stored in
the members' stored dtype (the widest of them). Nothing is trained.
"""

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from irujax.errors import ConfigError, IrujaxError

PROG = "python -m train.ensemble"
_DTYPE_ORDER = ("float16", "bfloat16", "float32")


def ensemble_meta(members: list[dict[str, Any]], *, paths: list[str],
                  command: str | None) -> dict[str, Any]:
    """The ensemble's meta.json (without ``format`` / ``stored_dtype``, which ``save`` adds)
    from its members' meta.json contents.

    Raises:
      ConfigError: fewer than two members, or members that cannot be combined (names the
        member and the field that differs).
    """
    if len(members) < 2:
        raise ConfigError(f"an ensemble needs two or more members, got {len(members)}",
                          field="--member")
    first = members[0]
    for path, m in zip(paths, members):
        if m.get("architecture") == "ensemble":
            raise ConfigError("is an ensemble already; give its members instead",
                              path=path, field="architecture")
        for key in ("modality", "num_classes", "class_names", "input_size", "grid"):
            if m.get(key) != first.get(key):
                raise ConfigError(f"{m.get(key)!r} differs from the first member's "
                                  f"{first.get(key)!r}", path=path, field=key)
    bev = first["modality"] == "bev"
    specs = [{"architecture": m["architecture"], "sizes": m["sizes"],
              "in_channels": int(m["in_channels"])} for m in members]
    return {
        "architecture": "ensemble",
        "sizes": {"members": specs},
        "modality": first["modality"],
        "in_channels": sum(s["in_channels"] for s in specs),
        "num_classes": first["num_classes"],
        "class_names": list(first["class_names"]),
        "input_size": list(first["input_size"]),
        "grid": first.get("grid"),
        "preprocess": first.get("preprocess"),
        "bev_input": "+".join(m.get("bev_input") or "intensity" for m in members) if bev else None,
        "combine": "mean of the members' class probabilities",
        "assembled": {"command": command, "members": list(paths)},
        "member_meta": members,
    }


def assemble(member_dirs: list[str], out: str | Path, *, force: bool = False,
             command: str | None = None) -> Path:
    """Loads the member checkpoints, writes the ensemble checkpoint ``out``; returns its path.

    Raises:
      ConfigError: ``out`` is, holds or lies in a member (never replaced, even with ``force``),
        or the members cannot be combined (``ensemble_meta``).
    """
    from flax import nnx

    from irujax import models
    from irujax.models import checkpoint
    from train.trainer import model_card

    target = Path(out).resolve()
    for p in member_dirs:
        member = Path(p).resolve()
        if target == member or target in member.parents or member in target.parents:
            raise ConfigError("is, holds or lies in a member checkpoint; write the ensemble "
                              "elsewhere", path=out, field="--out")
    loaded = [models.load(p) for p in member_dirs]
    meta = ensemble_meta([m for _, m in loaded], paths=[str(p) for p in member_dirs],
                         command=command)
    ens = nnx.eval_shape(lambda: models.build(
        "ensemble", in_channels=meta["in_channels"], num_classes=int(meta["num_classes"]),
        rngs=nnx.Rngs(0), members=meta["sizes"]["members"]))
    graphdef, state = nnx.split(ens)
    pure = nnx.to_pure_dict(state)
    for i, (net, _) in enumerate(loaded):
        pure["members"][i] = nnx.to_pure_dict(nnx.state(net))
    nnx.replace_by_pure_dict(state, pure)
    ens = nnx.merge(graphdef, state)
    dtype = max((m.get("stored_dtype", "float32") for _, m in loaded), key=_DTYPE_ORDER.index)
    saved_meta = {"format": checkpoint.FORMAT, **meta, "stored_dtype": dtype}
    return checkpoint.save(out, ens, meta, store_dtype=dtype, force=force,
                           files={"MODEL_CARD.md": model_card(saved_meta)})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--member", action="append", required=True, metavar="DIR",
                   help="a trained checkpoint directory (repeat, in input order)")
    p.add_argument("--out", required=True, help="the ensemble checkpoint directory")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    args = p.parse_args(argv)
    command = " ".join([PROG, *(shlex.quote(a) for a in argv)])
    try:
        path = assemble(args.member, args.out, force=args.force, command=command)
    except IrujaxError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return e.exit_code
    print(f"ensemble of {len(args.member)} networks in {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
