"""The greedy composite-field decoder: CIF/CAF fields of one image in, `Annotation`s out.

Modules, in the order of the algorithm (described step by step in `greedy`):

- `config`: `DecoderConfig` (the knobs) and the fixed constants of the rules;
- `skeleton`: what is computed once per keypoint model (bone arrays, adjacency, hop distances);
- `cells`: field cells as lookup keys, and the CIF vote map (step 1);
- `growth`: seeds, the CAF index and growing instances along the bones (steps 2-3), `Grown`;
- `fragments`: joining fragments split apart by missing joints (step 4);
- `scoring`: instance scores, keypoint NMS, thresholds and the fitted pose (steps 4-5);
- `greedy`: `CompositeFieldDecoder` and `decode`, which compose the steps.

Example::

    from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
    annotations = CompositeFieldDecoder("hand", stride=8, config=DecoderConfig(seed_threshold=0.3)).decode(cif, caf)
"""
from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.greedy import CompositeFieldDecoder, decode
from pifhands.decoder.growth import Grown

__all__ = ["CompositeFieldDecoder", "DecoderConfig", "Grown", "decode"]
