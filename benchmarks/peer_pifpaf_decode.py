"""Time OpenPifPaf 0.13.11's C++ CifCaf decoder on pre-computed fields (peer benchmark).

Run this with the PEER virtual environment's python (the one made by
``shared/peers/install_openpifpaf.sh``), not with the pifhands environment.
It imports only numpy, torch, openpifpaf and the standard library::

    $PIFHANDS_PEER_PYTHON benchmarks/peer_pifpaf_decode.py FIELDS.npz --repeats 20

It prints exactly ONE JSON line on stdout (all diagnostics go to stderr)::

    {"results": [{"case": i, "median_ms": ..., "n_annotations": ...,
                  "annotations": [[[x, y, c], ...], ...], ...}, ...], "config": {...}}

``annotations`` is ``ann.data`` of every returned ``openpifpaf.annotation.Annotation``
(pixel coordinates, i.e. field coordinates times the stride; ``c == 0`` marks a
keypoint that was not found).  Annotations come sorted by decreasing score, as
OpenPifPaf returns them.  Extra keys per case: ``min_ms``, ``max_ms``,
``mean_ms``, ``repeats``, ``scores`` (``ann.score``, which uses
``score_weights``), ``stride``, ``shape_cif``, ``shape_caf``.
``median_ms`` is the wall time (``time.perf_counter``) of one call of
``openpifpaf.decoder.CifCaf.__call__`` on ready torch tensors, i.e. the C++
decode plus the conversion to Python ``Annotation`` objects: what an
OpenPifPaf user pays per image after the network.  One warm-up call (``--warmup``)
per case is not timed (the first call allocates the high-resolution buffers).

Input file (``numpy.savez``), for every case ``i`` in ``range(n_cases)``
--------------------------------------------------------------------------
``n_cases``        scalar int (if absent, cases are found from the ``cif_*`` keys)
``stride``         scalar int, pixels per field cell (``stride_i`` overrides it per case)
``cif_i``          float32 (K, 5, H, W)  -- see LAYOUT below
``caf_i``          float32 (B, 8, H, W)  -- see LAYOUT below
``skeleton_i``     int (B, 2), 1-based keypoint indices (OpenPifPaf convention)
``keypoints_i``    str (K,) keypoint names (a numpy unicode array; object arrays need
                   ``--allow-pickle``)
``sigmas_i``       float (K,)
``pose_i``         float (K, 3) or (K, 2), upright reference pose (metadata only: the
                   CifCaf decoder never reads it)
``score_weights_i`` optional float (K,): only changes ``ann.score`` (reported as
                   ``scores``), and in 0.13.11 these are RANK weights:
                   ``score = sum(w_normalised * sort(conf, descending))``, not per-keypoint
                   weights.  The C++ NMS ordering and the instance threshold ignore them
                   and use the plain mean keypoint confidence.
``layout``         optional scalar str, ``"openpifpaf"`` (default) or ``"conf-first"``;
                   ``--layout`` overrides it.

LAYOUT: what the 0.13.11 decoder really reads
---------------------------------------------
Checked against the 0.13.11 sources (``network/heads.py`` CompositeField4 in eval
mode, ``decoder/cifcaf.py``, ``csrc/src/{cif_hr,cif_seeds,caf_scored,cifcaf}.cpp``).
A head has ``1 + n_confidences + 2 * n_vectors + n_scales`` channels and the
confidence is channel **1**, not 0:

* CIF  (K, 5, H, W): ``[0] unused, [1] confidence, [2] x, [3] y, [4] scale``
* CAF  (B, 8, H, W): ``[0] unused, [1] confidence, [2] x1, [3] y1, [4] x2, [5] y2,
  [6] s1, [7] s2``

Channel 0 is an untrained spare channel in 0.13 (no loss touches it, no decoder
reads it); there is no Laplace spread ``b`` in the decoder input at all.
Confidences are probabilities in [0, 1] (already through the sigmoid).  x, y (x1,
y1, x2, y2) are ABSOLUTE positions in field coordinates (the head adds the cell
index to the regressed offset), i.e. ``pixel / stride``; the decoder multiplies
them by the stride, so field cell (i, j) sits at pixel (i * stride, j * stride),
with no half-cell shift.  Scales are in field units too (softplus output,
multiplied by the stride inside the decoder): CIF scale ~ the joint scale
(``cif_hr`` blurs with sigma = max(1, 0.5 * scale * stride) px and seeds carry
``scale * stride``), CAF s1/s2 are the joint scales at the two ends (the grown joint
gets ``s2 * stride``; reverse matching rejects when |dx|+|dy| > the start joint's
scale).  Skeleton pair (a, b) means CAF vector 1 points at keypoint a and vector 2
at keypoint b.

``--layout conf-first`` accepts instead CIF ``[conf, x, y, b, scale]`` and CAF
``(B, 9, H, W) [conf, x1, y1, x2, y2, b1, b2, s1, s2]`` and converts them (outside
the timed region) to the layout above, putting ``b`` / ``b1`` into the unused channel
and dropping ``b2``.  A confidence channel with values outside [0, 1] is rejected:
that almost always means the wrong layout.

Thresholds (how a 0.13.11 user sets them)
-----------------------------------------
They are process-wide static fields of the C++ classes, set through
``openpifpaf.decoder.cli(parser)`` + ``openpifpaf.decoder.configure(args)``, the same
path as ``python -m openpifpaf.predict --seed-threshold ...``.  This script builds
that parser and feeds it ``--seed-threshold`` / ``--keypoint-threshold`` /
``--instance-threshold`` (defaults 0.2 / 0.15 / 0.15) plus anything in
``--openpifpaf-args`` (e.g. ``--openpifpaf-args="--cif-th 0.3 --force-complete-pose"``;
the ``=`` is needed because the value starts with a dash).  The values in effect are
echoed under ``config`` in the JSON line.
They end up in:

* seed threshold     -> ``decoder.utils.CifSeeds.set_threshold`` (also CifDetSeeds)
* keypoint threshold -> ``torch.classes.openpifpaf_decoder.CifCaf.set_keypoint_threshold``
  (while growing) and ``decoder.utils.nms.Keypoints.set_keypoint_threshold``
  (zeroes keypoints with confidence <= it after NMS).  Quirk of 0.13.11's
  ``CifCaf.configure``: when the keypoint threshold is above the seed threshold it
  lowers the GROWING threshold to the seed threshold (with a warning) but the NMS
  threshold keeps the requested value, so ``--keypoint-threshold 0.5`` alone grows
  with 0.2 and then wipes every keypoint <= 0.5.  Raise ``--seed-threshold`` too.
  ``--force-complete-pose`` sets both to 0.
* instance threshold -> ``decoder.utils.nms.Keypoints.set_instance_threshold``
  (on the unweighted mean keypoint confidence)

Seeds are rescored as ``0.9 * cifhr + 0.1 * confidence``, and a keypoint outside the
high-resolution map (x < -0.49 px or x > (W - 1) * stride + 0.49 px, same for y) gets
cifhr = -1, so it can never seed.
"""

import argparse
import contextlib
import json
import logging
import os
import shlex
import statistics
import sys
import time

import numpy as np
import torch

import openpifpaf

LOG = logging.getLogger('peer_pifpaf_decode')

LAYOUTS = ('openpifpaf', 'conf-first')


class InputError(ValueError):
    """The .npz file does not hold what this script needs."""


@contextlib.contextmanager
def stdout_to_stderr():
    """Send everything written to file descriptor 1 (C++ std::cout included) to stderr.

    OpenPifPaf's C++ code prints "UserInfo: resizing cifhr buffer" with std::cout;
    this keeps stdout clean for the single JSON line.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def cli():
    parser = argparse.ArgumentParser(
        description=__doc__.split('\n', 1)[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
        epilog='See the module docstring for the input layout.',
    )
    parser.add_argument('fields', help='.npz file with the cases')
    parser.add_argument('--repeats', type=int, default=10, help='timed decodes per case')
    parser.add_argument('--warmup', type=int, default=1, help='untimed decodes per case first')
    parser.add_argument('--seed-threshold', type=float, default=None,
                        help='openpifpaf --seed-threshold (0.13.11 default 0.2)')
    parser.add_argument('--keypoint-threshold', type=float, default=None,
                        help='openpifpaf --keypoint-threshold (0.13.11 default 0.15)')
    parser.add_argument('--instance-threshold', type=float, default=None,
                        help='openpifpaf --instance-threshold (0.13.11 default 0.15)')
    parser.add_argument('--openpifpaf-args', default='',
                        help='more openpifpaf decoder CLI arguments as one string; write '
                             'it with "=" when it starts with a dash, e.g. '
                             '--openpifpaf-args="--cif-th 0.2 --force-complete-pose"')
    parser.add_argument('--layout', choices=LAYOUTS, default=None,
                        help='channel layout of cif_i/caf_i (default: the file\'s "layout" '
                             'entry, else openpifpaf)')
    parser.add_argument('--cases', default=None,
                        help='comma separated case indices to run (default: all)')
    parser.add_argument('--threads', type=int, default=None,
                        help='torch.set_num_threads (the C++ decoder itself is single threaded)')
    parser.add_argument('--allow-pickle', action='store_true',
                        help='allow object arrays (e.g. keypoint names) in the .npz')
    parser.add_argument('--debug', action='store_true')
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error('--repeats must be >= 1')
    if args.warmup < 0:
        parser.error('--warmup must be >= 0')
    return args


def configure_openpifpaf(args):
    """Set the decoder thresholds exactly as the openpifpaf 0.13.11 CLI does."""
    argv = []
    for flag, value in (('--seed-threshold', args.seed_threshold),
                        ('--keypoint-threshold', args.keypoint_threshold),
                        ('--instance-threshold', args.instance_threshold)):
        if value is not None:
            argv += [flag, repr(float(value))]
    argv += shlex.split(args.openpifpaf_args)

    pp_parser = argparse.ArgumentParser(prog='openpifpaf-decoder', allow_abbrev=False)
    openpifpaf.decoder.cli(pp_parser)
    pp_args = pp_parser.parse_args(argv)
    openpifpaf.decoder.configure(pp_args)

    utils = openpifpaf.decoder.utils
    cpp_cifcaf = torch.classes.openpifpaf_decoder.CifCaf
    return {
        'openpifpaf_version': openpifpaf.__version__,
        'torch_version': torch.__version__,
        'torch_threads': torch.get_num_threads(),
        'openpifpaf_argv': argv,
        'seed_threshold': utils.CifSeeds.get_threshold(),
        'keypoint_threshold': cpp_cifcaf.get_keypoint_threshold(),
        'keypoint_threshold_rel': cpp_cifcaf.get_keypoint_threshold_rel(),
        'nms_keypoint_threshold': utils.nms.Keypoints.get_keypoint_threshold(),
        'instance_threshold': utils.nms.Keypoints.get_instance_threshold(),
        'cif_th': utils.CifHr.get_threshold(),
        'caf_th': utils.CafScored.get_default_score_th(),
        'force_complete': cpp_cifcaf.get_force_complete(),
        'greedy': cpp_cifcaf.get_greedy(),
        'reverse_match': cpp_cifcaf.get_reverse_match(),
    }


def _get(npz, key, required=True):
    if key not in npz.files:
        if required:
            raise InputError(f'missing array {key!r} (have: {sorted(npz.files)})')
        return None
    try:
        return npz[key]
    except ValueError as exc:  # object arrays without allow_pickle
        raise InputError(f'cannot read {key!r}: {exc} (store strings as a numpy unicode '
                         'array, or pass --allow-pickle)') from exc


def _scalar(value, key):
    arr = np.asarray(value)
    if arr.size != 1:
        raise InputError(f'{key!r} must be a scalar, got shape {arr.shape}')
    return arr.reshape(()).item()


def case_indices(npz, selection):
    if 'n_cases' in npz.files:
        indices = list(range(int(_scalar(npz['n_cases'], 'n_cases'))))
    else:
        indices = sorted(int(k[4:]) for k in npz.files
                         if k.startswith('cif_') and k[4:].isdigit())
    if selection:
        wanted = [int(s) for s in selection.split(',') if s.strip()]
        missing = [i for i in wanted if i not in indices]
        if missing:
            raise InputError(f'cases {missing} not in file (have {indices})')
        indices = wanted
    if not indices:
        raise InputError('no cases in file')
    return indices


def _check_confidence(conf, name):
    lo, hi = float(conf.min()), float(conf.max())
    if lo < -1e-3 or hi > 1.0 + 1e-3:
        raise InputError(
            f'{name}: confidence channel spans [{lo:.3g}, {hi:.3g}], expected probabilities in '
            '[0, 1]; wrong --layout, or logits not passed through a sigmoid?')


def to_openpifpaf_layout(cif, caf, layout, i):
    """Return float32 C-contiguous (K, 5, H, W) and (B, 8, H, W) in the 0.13.11 layout."""
    if layout == 'conf-first':
        if cif.shape[1] != 5 or caf.shape[1] != 9:
            raise InputError(f'case {i}: conf-first layout needs cif (K,5,H,W) and caf (B,9,H,W), '
                             f'got {cif.shape} and {caf.shape}')
        # cif [c, x, y, b, s] -> [b, c, x, y, s]
        cif = cif[:, [3, 0, 1, 2, 4]]
        # caf [c, x1, y1, x2, y2, b1, b2, s1, s2] -> [b1, c, x1, y1, x2, y2, s1, s2]
        caf = caf[:, [5, 0, 1, 2, 3, 4, 7, 8]]
    elif cif.shape[1] != 5 or caf.shape[1] != 8:
        hint = ' (9 CAF channels: conf-first layout? pass --layout conf-first)' \
            if caf.ndim == 4 and caf.shape[1] == 9 else ''
        raise InputError(f'case {i}: openpifpaf layout needs cif (K,5,H,W) and caf (B,8,H,W), '
                         f'got {cif.shape} and {caf.shape}{hint}')
    cif = np.ascontiguousarray(cif, dtype=np.float32)
    caf = np.ascontiguousarray(caf, dtype=np.float32)
    # channel 0 is never read; everything else must be finite (NaN positions are UB in C++)
    for name, arr in ((f'cif_{i}', cif), (f'caf_{i}', caf)):
        used = arr[:, 1:]
        if not np.all(np.isfinite(used)):
            raise InputError(f'{name}: non-finite values in the decoder channels')
        _check_confidence(arr[:, 1], name)
    return cif, caf


def load_case(npz, i, layout_default, stride_default):
    cif = _get(npz, f'cif_{i}')
    caf = _get(npz, f'caf_{i}')
    skeleton = np.asarray(_get(npz, f'skeleton_{i}'))
    keypoints = [str(k) for k in np.asarray(_get(npz, f'keypoints_{i}')).reshape(-1)]
    sigmas = np.asarray(_get(npz, f'sigmas_{i}'), dtype=np.float64).reshape(-1)
    pose = np.asarray(_get(npz, f'pose_{i}'), dtype=np.float64)
    score_weights = _get(npz, f'score_weights_{i}', required=False)
    stride_i = _get(npz, f'stride_{i}', required=False)
    stride = stride_default if stride_i is None else _scalar(stride_i, f'stride_{i}')
    if stride is None:
        raise InputError('missing array \'stride\'')
    if float(stride) != int(stride) or int(stride) < 1:
        raise InputError(f'case {i}: stride must be a positive integer (C++ takes int64), '
                         f'got {stride}')
    stride = int(stride)

    if cif.ndim != 4 or caf.ndim != 4:
        raise InputError(f'case {i}: cif/caf must be 4-d, got {cif.shape} and {caf.shape}')
    n_kp = len(keypoints)
    if cif.shape[0] != n_kp:
        raise InputError(f'case {i}: cif has {cif.shape[0]} fields but {n_kp} keypoints')
    if cif.shape[2:] != caf.shape[2:]:
        raise InputError(f'case {i}: cif {cif.shape} and caf {caf.shape} differ in H, W')
    if skeleton.ndim != 2 or skeleton.shape[1] != 2 or skeleton.shape[0] != caf.shape[0]:
        raise InputError(f'case {i}: skeleton shape {skeleton.shape} does not match caf '
                         f'{caf.shape} (want (B, 2))')
    if not np.issubdtype(skeleton.dtype, np.integer):
        if not np.all(skeleton == np.round(skeleton)):
            raise InputError(f'case {i}: skeleton must hold integers')
    skeleton = skeleton.astype(np.int64)
    if skeleton.min() < 1 or skeleton.max() > n_kp:
        raise InputError(f'case {i}: skeleton indices must be 1-based in [1, {n_kp}], got '
                         f'[{skeleton.min()}, {skeleton.max()}]')
    if sigmas.shape != (n_kp,):
        raise InputError(f'case {i}: sigmas shape {sigmas.shape}, want ({n_kp},)')
    if pose.ndim != 2 or pose.shape[0] != n_kp or pose.shape[1] not in (2, 3):
        raise InputError(f'case {i}: pose shape {pose.shape}, want ({n_kp}, 3)')
    if pose.shape[1] == 2:
        pose = np.concatenate([pose, np.full((n_kp, 1), 2.0)], axis=1)
    if score_weights is not None:
        score_weights = [float(w) for w in np.asarray(score_weights).reshape(-1)]
        if len(score_weights) != n_kp:
            raise InputError(f'case {i}: score_weights has {len(score_weights)} entries, '
                             f'want {n_kp}')

    cif, caf = to_openpifpaf_layout(cif, caf, layout_default, i)
    return {
        'cif': cif, 'caf': caf, 'stride': stride,
        'skeleton': [(int(a), int(b)) for a, b in skeleton],
        'keypoints': keypoints, 'sigmas': [float(s) for s in sigmas], 'pose': pose,
        'score_weights': score_weights,
    }


def build_decoder(case):
    cif_meta = openpifpaf.headmeta.Cif(
        'cif', 'peerbench',
        keypoints=case['keypoints'],
        sigmas=case['sigmas'],
        pose=case['pose'],
        draw_skeleton=case['skeleton'],
        score_weights=case['score_weights'],
    )
    caf_meta = openpifpaf.headmeta.Caf(
        'caf', 'peerbench',
        keypoints=case['keypoints'],
        sigmas=case['sigmas'],
        pose=case['pose'],
        skeleton=case['skeleton'],
    )
    # normally set by the network's Shell; stride = base_stride // upsample_stride
    for index, meta in enumerate((cif_meta, caf_meta)):
        meta.head_index = index
        meta.base_stride = case['stride']
        meta.upsample_stride = 1
        assert meta.stride == case['stride']
    return openpifpaf.decoder.CifCaf([cif_meta], [caf_meta])


def run_case(i, case, repeats, warmup):
    decoder = build_decoder(case)
    fields = [torch.from_numpy(case['cif']), torch.from_numpy(case['caf'])]
    annotations = None
    for _ in range(warmup):
        annotations = decoder(fields)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        annotations = decoder(fields)
        times.append(time.perf_counter() - start)
    times_ms = [t * 1000.0 for t in times]
    return {
        'case': i,
        'median_ms': statistics.median(times_ms),
        'min_ms': min(times_ms),
        'max_ms': max(times_ms),
        'mean_ms': statistics.fmean(times_ms),
        'repeats': repeats,
        'n_annotations': len(annotations),
        'annotations': [np.asarray(ann.data, dtype=np.float64).tolist() for ann in annotations],
        'scores': [float(ann.score) for ann in annotations],
        'stride': case['stride'],
        'shape_cif': list(case['cif'].shape),
        'shape_caf': list(case['caf'].shape),
    }


def main():
    args = cli()
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        stream=sys.stderr)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    if not args.debug:
        torch.ops.openpifpaf.set_quiet(True)

    try:
        with stdout_to_stderr():
            config = configure_openpifpaf(args)
            with np.load(args.fields, allow_pickle=args.allow_pickle) as npz:
                layout = args.layout
                if layout is None:
                    file_layout = _get(npz, 'layout', required=False)
                    layout = 'openpifpaf' if file_layout is None \
                        else str(_scalar(file_layout, 'layout'))
                if layout not in LAYOUTS:
                    raise InputError(f'unknown layout {layout!r}, want one of {LAYOUTS}')
                stride = _get(npz, 'stride', required=False)
                stride = None if stride is None else _scalar(stride, 'stride')
                config['layout'] = layout
                indices = case_indices(npz, args.cases)
                cases = [(i, load_case(npz, i, layout, stride)) for i in indices]
            results = []
            for i, case in cases:
                results.append(run_case(i, case, args.repeats, args.warmup))
                LOG.info('case %d: %.2f ms, %d annotations',
                         i, results[-1]['median_ms'], results[-1]['n_annotations'])
    except InputError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2

    print(json.dumps({'results': results, 'config': config}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
