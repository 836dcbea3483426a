"""OpenPifPaf 0.13.11 end to end on image files (peer benchmark): decode, resize, network, decoding.

Run this with the PEER virtual environment's python (``shared/peers/install_openpifpaf.sh``):

    $PIFHANDS_PEER_PYTHON benchmarks/peer_pifpaf_predict.py IMAGE... --long-edges 321 481 641 --repeats 3

For each long edge, every image is read with PIL, converted to RGB, transformed by OpenPifPaf's
own evaluation preprocessing (RescaleAbsolute(long edge), CenterPadTight(16), normalisation),
and run through ``decoder.batch(net, x)`` (shufflenetv2k16 with its CIF/CAF heads, then the C++
CifCaf decoder), all timed together per image (wall clock, and this process's CPU time, which a
loaded machine disturbs less). The network has random weights (no pretrained
checkpoint can be downloaded here): its time is that of the trained network, its decoder time
depends on the fields it makes, so the network and decoder shares are reported too. Prints one
JSON object on stdout.
"""
import argparse
import contextlib
import json
import os
import statistics
import sys
import time

import numpy as np
import PIL.Image
import torch

import openpifpaf
from openpifpaf.plugins.coco import CocoKp


@contextlib.contextmanager
def stdout_to_stderr():
    """The C++ decoder prints to std::cout: keep stdout for the JSON line."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n', 1)[0])
    ap.add_argument('images', nargs='+')
    ap.add_argument('--long-edges', type=int, nargs='+', default=[321, 481, 641])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--threads', type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    with stdout_to_stderr():
        dm = CocoKp()
        net, _ = openpifpaf.network.Factory(base_name='shufflenetv2k16').factory(head_metas=dm.head_metas)
        net.eval()
        decode = openpifpaf.decoder.factory(net.head_metas)
        result = {'peer': 'openpifpaf %s shufflenetv2k16 (random weights), CifCaf C++' % openpifpaf.__version__,
                  'torch_threads': torch.get_num_threads(), 'rows': []}
        for edge in args.long_edges:
            preprocess = openpifpaf.transforms.Compose([
                openpifpaf.transforms.NormalizeAnnotations(),
                openpifpaf.transforms.RescaleAbsolute(edge),
                openpifpaf.transforms.CenterPadTight(16),
                openpifpaf.transforms.EVAL_TRANSFORM,
            ])
            total, cpu, nn, dec, found = [], [], [], [], []
            for rep in range(args.repeats + 1):           # the first pass warms up, untimed
                for path in args.images:
                    t0, c0 = time.perf_counter(), time.process_time()
                    with open(path, 'rb') as f:
                        image = PIL.Image.open(f).convert('RGB')
                    x, _, _ = preprocess(image, [], None)
                    with torch.no_grad():
                        preds = decode.batch(net, x.unsqueeze(0))[0]
                    t1, c1 = time.perf_counter(), time.process_time()
                    if rep:
                        total.append(t1 - t0)
                        cpu.append(c1 - c0)
                        nn.append(decode.last_nn_time)
                        dec.append(decode.last_decoder_time)
                        found.append(len(preds))
            result['rows'].append({'long_edge': edge, 'median_ms': 1e3 * statistics.median(total),
                                   'cpu_ms': 1e3 * statistics.median(cpu),
                                   'network_ms': 1e3 * statistics.median(nn),
                                   'decoder_ms': 1e3 * statistics.median(dec),
                                   'instances_per_image': float(np.mean(found)), 'n': len(total)})
    print(json.dumps(result))


if __name__ == '__main__':
    main()
