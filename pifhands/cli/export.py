"""`pifhands export`: a checkpoint's network as an ONNX model, checked against PyTorch."""
from __future__ import annotations

import argparse
from pathlib import Path

from pifhands._util.outputs_guard import claim_outputs
from pifhands.cli.common import positive_int, print_table
from pifhands.errors import UserError

#: largest difference between the ONNX Runtime and PyTorch fields that the check accepts, relative to
#: max(1, |value|): absolute for confidences, relative for positions and lengths in pixels
TOLERANCE = 1e-4


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a checkpoint's network to ONNX",
                       description="Writes an ONNX model: RGB uint8 images (N, H, W, 3) in, the decoded CIF "
                                   "(N, K, 5, h, w) and CAF (N, B, 9, h, w) fields out, batch, height and width "
                                   "dynamic; the keypoint model, network and decoder settings in its metadata. "
                                   "Then runs it in ONNX Runtime beside PyTorch on random images and fails if the "
                                   f"fields differ by more than {TOLERANCE:g} (relative to max(1, |value|)). "
                                   "The hand zoom stage is not exported "
                                   "(predict --backend onnxruntime runs it in PyTorch).")
    p.add_argument("--checkpoint", required=True, help="a pifhands checkpoint")
    p.add_argument("--onnx", required=True, metavar="FILE", help="the ONNX file to write")
    p.add_argument("--opset", type=positive_int, default=None, help="ONNX opset (default: pifhands' tested one)")
    p.add_argument("--no-ema", action="store_true", help="export the raw weights, not the EMA weights")
    p.add_argument("--check-size", type=positive_int, default=161, metavar="PX",
                   help="side of the random check images (default 161)")
    p.add_argument("--no-check", action="store_true", help="skip the comparison with PyTorch")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pifhands.inference.backends import field_differences
    from pifhands.inference.export import OPSET, export_onnx, onnx_metadata
    from pifhands.inference.thresholds import checkpoint_recipe
    from pifhands.network.checkpoint import load_network, read_checkpoint

    target = Path(args.onnx)
    if target.exists() and target.is_dir():
        raise UserError(f"--onnx {target} is a folder; name the file to write")
    if not target.parent.exists():
        raise UserError(f"the folder of --onnx {target} does not exist")
    claim_outputs([("--onnx", target)], [("--checkpoint", args.checkpoint)])
    data = read_checkpoint(args.checkpoint)
    net = load_network(data, use_ema=not args.no_ema)
    recipe = checkpoint_recipe(data)
    opset = args.opset or OPSET
    try:  # the decoder settings every road takes from this checkpoint (`stored_decoder_config`)
        meta = onnx_metadata(net, recipe, opset, str(args.checkpoint))
    except ValueError as exc:
        raise UserError(f"{args.checkpoint}: {exc}") from None
    model = export_onnx(net, target, opset=opset, metadata=meta)
    rows = [("ONNX file", str(target)), ("size (MiB)", len(model) / 2 ** 20), ("opset", opset),
            ("keypoint model", net.keypoint_model.name), ("input", "images_rgb_uint8 (N, H, W, 3) uint8"),
            ("outputs", "cif_decoded (N, K, 5, h, w), caf_decoded (N, B, 9, h, w)"),
            ("hand zoom", "not exported (runs in PyTorch)" if data.get("hand_zoom") else "none in the checkpoint")]
    status = 0
    if not args.no_check:
        s = args.check_size
        shapes = [(1, s, s + 2 * net.stride * 4), (2, s + 4 * net.stride, s)]
        shapes = [(n, h - (h - 1) % net.stride, w - (w - 1) % net.stride) for n, h, w in shapes]  # k * stride + 1
        absolute, relative = field_differences(net, model, shapes)
        rows += [(f"max |ONNX - PyTorch| ({len(shapes)} random batches)", f"{absolute:.2e}"),
                 ("max |ONNX - PyTorch| / max(1, |PyTorch|)", f"{relative:.2e}")]
        if not relative <= TOLERANCE:
            status = 1
    print_table(rows, title=f"export {args.checkpoint}")
    if status:
        print(f"pifhands export: error: the ONNX fields differ from PyTorch's by more than {TOLERANCE:g}")
    return status
