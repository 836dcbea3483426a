"""The greedy composite-field decoder: CIF/CAF fields of one image in, `Annotation`s out.

Modules, in the order of the algorithm (described step by step in `greedy`):

- `config`: `DecoderConfig` (the knobs) and the fixed constants of the rules;
- `skeleton`: what is computed once per keypoint model (bone arrays, adjacency, hop distances);
- `cells`: field cells as lookup keys, the two ways rows are filed by them, and the CIF vote map (step 1);
- `growth`: the vote map, seeds and growing instances along the bones (steps 1-3), `Grown`, with
  `onebyone` (seed after seed, plain Python: few instances, skeletons with cycles) and `waves`
  (crowds: many seeds at once, every connection of a step in one vectorised batch);
- `fragments`: joining fragments split apart by missing joints (step 4);
- `scoring`: instance scores, keypoint NMS, thresholds and the fitted pose (steps 4-5);
- `greedy`: `CompositeFieldDecoder` and `decode`, which compose the steps.

Example::

    from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
    annotations = CompositeFieldDecoder("hand", stride=8, config=DecoderConfig(seed_threshold=0.3)).decode(cif, caf)
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "DecoderConfig": "pifhands.decoder.config",
    "CompositeFieldDecoder": "pifhands.decoder.greedy",
    "decode": "pifhands.decoder.greedy",
    "Grown": "pifhands.decoder.growth",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
