"""`pifhands train-lifter`: train a 2D -> 3D hand lifter on synthetic hands and write its file."""
from __future__ import annotations

import argparse
from pathlib import Path

from pifhands._util.outputs_guard import claim_outputs
from pifhands.errors import UserError
from pifhands.cli.common import command_inputs, positive_float, positive_int, print_table


#: --weights -> the graph convolution's LifterConfig settings
GRAPH_WEIGHTS = {"per-joint": {"joint_weights": True, "per_joint": False, "learn_adjacency": True},
                 "modulated": {"joint_weights": False, "per_joint": True, "learn_adjacency": True},
                 "shared": {"joint_weights": False, "per_joint": False, "learn_adjacency": False}}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-lifter", help="train a 2D -> 3D hand lifter on synthetic hands",
                       description="Trains a residual graph network (or the MLP control) that lifts 21 2D hand "
                                   "joints and the handedness to palm-centred 3D, on hands drawn from the "
                                   "synthetic world's kinematic hand under random pinhole cameras; validates "
                                   "on hands from a disjoint seed.")
    p.add_argument("-o", "--output", default="lifter.pt", help="the lifter file to write (default: lifter.pt)")
    p.add_argument("--kind", choices=("graph", "mlp"), default="graph", help="network (default: graph)")
    p.add_argument("--minutes", type=positive_float, default=10.0,
                   help="CPU-time budget of the training process in minutes (default: 10)")
    p.add_argument("--steps", type=positive_int, default=None, help="stop after this many steps (at the latest)")
    p.add_argument("--hidden", type=positive_int, default=None, help="channels per joint (graph; default 64) "
                                                                    "or width / 8 (mlp; default 64)")
    p.add_argument("--blocks", type=positive_int, default=None, help="residual blocks (default: 3 graph, 4 mlp)")
    p.add_argument("--weights", choices=tuple(GRAPH_WEIGHTS), default="per-joint",
                   help="graph: per-joint (a weight matrix per joint, with a learnable adjacency offset; the "
                        "default), modulated (one shared matrix, a per-joint modulation of its output and the "
                        "adjacency offset) or shared (a plain shared-weight graph convolution)")
    p.add_argument("--refine", action="store_true",
                   help="graph: a final fully connected correction from all joints' features")
    p.add_argument("--batch-size", type=positive_int, default=256)
    p.add_argument("--lr", type=positive_float, default=8e-3, help="peak learning rate (default: 8e-3)")
    p.add_argument("--seed", type=int, default=0, help="training seed (validation uses a disjoint one)")
    p.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads (default: 1)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch
    from tqdm import tqdm

    from pifhands.lifter.checkpoint import save_lifter
    from pifhands.lifter.network import LifterConfig
    from pifhands.lifter.train import TrainConfig, train_lifter

    out = Path(args.output)
    if out.exists() and not args.force:  # stricter than the outputs rule: a lifter file is minutes of training
        raise UserError(f"{out} exists; pass --force to overwrite it")
    claim_outputs([("-o", out)], command_inputs(args), force=args.force, force_flag="--force")
    torch.set_num_threads(args.threads)
    defaults = {"graph": (64, 3), "mlp": (64, 4)}[args.kind]
    graph = {**GRAPH_WEIGHTS[args.weights], "refine": args.refine} if args.kind == "graph" else {}
    lifter = LifterConfig(kind=args.kind, hidden=args.hidden or defaults[0], blocks=args.blocks or defaults[1],
                          **graph)
    train = TrainConfig(batch_size=args.batch_size, lr=args.lr, seed=args.seed, minutes=args.minutes,
                        max_steps=args.steps)
    bar = tqdm(total=1000, desc=f"train-lifter {args.kind}", unit="‰", disable=args.no_progress)

    def progress(step: int, frac: float, loss: float) -> None:
        bar.n = int(frac * 1000)
        bar.set_postfix(step=step, loss=f"{loss:.4f}", refresh=False)
        bar.refresh()

    result = train_lifter(lifter, train, progress=progress)
    bar.n = 1000
    bar.close()
    save_lifter(result.bundle, out)
    shape = f"{args.weights} weights{', refined' if args.refine else ''}, " if args.kind == "graph" else ""
    print_table([("network", f"{args.kind} ({shape}hidden {lifter.hidden}, {lifter.blocks} blocks)"),
                 ("steps", result.steps), ("cpu minutes", round(result.cpu_s / 60, 2)),
                 ("wall minutes", round(result.wall_s / 60, 2)),
                 ("validation MPJPE, root-relative at GT scale (mm)", round(result.val_mpjpe_gt_scale_mm, 2)),
                 ("written", str(out))], title="train-lifter")
    return 0
