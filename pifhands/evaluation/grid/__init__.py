"""The decoder threshold grid: every (seed, instance, keypoint) threshold combination on cached fields.

    >>> from pifhands.evaluation.grid import GridSpec, recommend, run_grid
    >>> spec = GridSpec((0.001, 0.01, 0.1, 0.2), (0.001, 0.01, 0.1, 0.2), (0.15,))
    >>> result = run_grid(cache, samples, spec, base_config)                  # doctest: +SKIP
    >>> best = recommend(result["rows"])                                      # doctest: +SKIP

The network runs once per image (`pifhands.evaluation.fieldcache`); only decoding repeats, and less
often than there are combinations. Seeds are visited from the strongest down, so a higher seed
threshold grows a prefix of the instances grown at the lowest one (`pifhands.decoder.Grown`): one
growth per image serves every seed threshold. Instance and keypoint thresholds act only on the
decoder's last step (keypoints below `keypoint_threshold` lose their confidence, the instance
score is recomputed, instances below `instance_threshold` are dropped), so finishing that growth
once per seed threshold with both at 0 and without the final cut to `max_instances`
(`finish(..., keep_all=True)`) gives every (instance, keypoint) combination by filtering and
cutting (`derive`). Where the seeds were not visited in score order (unequal score weights), each
seed threshold is decoded at thresholds 0 instead; where that decoding hit `max_instances`, the
cap may have cut off instances that a higher threshold would let in; they all score at most the
lowest score kept (thresholds only lower scores), so the filter stays exact for instance
thresholds above that score, and the image is decoded directly for the others.
`exact=True` decodes every combination directly; the
tests check that both give the same instances.

Metrics per combination:

- `AP`, `AP50`, `AP75`, `AR`: pycocotools OKS AP/AR over all keypoints (`pifhands.evaluation.coco`).
- `duplicate_rate`: predictions (best first, up to 100 per image) that reach OKS >= 0.5 with a
  ground truth only when counting ground truths already matched by a higher-scoring
  prediction, divided by all predictions. Matching is COCO's greedy one: each prediction takes
  the unmatched ground truth with the highest OKS >= 0.5.
- `miss_rate`: ground-truth instances (not crowd, with a labelled keypoint) that no prediction
  reaches with OKS >= 0.5, divided by all ground-truth instances.
- `false_positive_rate`: predictions with OKS < 0.5 to every ground truth, per prediction.

OKS is the COCO similarity with the stated area rule (`pifhands.evaluation.coco.oks_area`); a
predicted joint counts when it states a position or a confidence, as in the AP computation.

Recommendation (`recommend`): the highest AP; combinations within `tolerance` (default 0.001) of
it tie, and among ties the highest seed threshold wins, then the highest instance threshold, then
the highest keypoint threshold (higher thresholds decode faster and keep fewer duplicates).

Modules: `spec` (GridSpec, the threshold names), `search` (run_grid and its steps), `derivation`
(`derive`: one decoding filtered to an instance/keypoint threshold pair), `counts` (duplicates, misses),
`choose` (recommend, tradeoff_summary), `table` (CSV, printed table, the output folder). The
heatmaps are drawn by `pifhands.viz.heatmaps`; the recommendation is written into a recipe by
`pifhands.training.recipe_writer`.
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "recommend": "pifhands.evaluation.grid.choose",
    "tradeoff_summary": "pifhands.evaluation.grid.choose",
    "MATCH_OKS": "pifhands.evaluation.grid.counts",
    "match_counts": "pifhands.evaluation.grid.counts",
    "derive": "pifhands.evaluation.grid.derivation",
    "run_grid": "pifhands.evaluation.grid.search",
    "score_combination": "pifhands.evaluation.grid.search",
    "GridSpec": "pifhands.evaluation.grid.spec",
    "THRESHOLD_KEYS": "pifhands.evaluation.grid.spec",
    "TIE_TOLERANCE": "pifhands.evaluation.grid.spec",
    "recommendation_rule": "pifhands.evaluation.grid.spec",
    "CSV_COLUMNS": "pifhands.evaluation.grid.table",
    "format_grid": "pifhands.evaluation.grid.table",
    "grid_csv": "pifhands.evaluation.grid.table",
    "write_outputs": "pifhands.evaluation.grid.table",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
