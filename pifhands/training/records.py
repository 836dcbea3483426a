"""Where training and validation records (image reference, Sample) come from."""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Mapping

from pifhands.annotations.sample import Sample, samples_from_coco
from pifhands.datasets.mapping import select_keypoints
from pifhands.errors import UserError
from pifhands.skeletons import get_model
from pifhands.synthetic.config import GENERATOR_VERSION
from pifhands.training.recipe import merged_config

LOG = logging.getLogger(__name__)
Record = tuple[Any, Sample]


def _data(config: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe's `data` section over its defaults (`pifhands.training.recipe.default_config`)."""
    return merged_config(config)["data"]


def _synthetic_seed(data: Mapping[str, Any]) -> int | None:
    seed = data["synthetic_seed"]
    return None if seed is None else int(seed)


def synthetic_cache(config: Mapping[str, Any], split: str, n: int) -> Path:
    """The cache folder of n synthetic images of a split.

    Keyed by preset, split, count, seed and the generator's version, so that a changed
    generator never reuses the images of an older one.
    """
    data = _data(config)
    root = Path(data["cache_dir"] or Path.home() / ".cache" / "pifhands" / "synthetic")
    seed = _synthetic_seed(data)
    return root / (f"{data['synthetic_preset']}-{split}-{n}-seed{'preset' if seed is None else seed}"
                   f"-v{GENERATOR_VERSION}")


def complete_synthetic_cache(config: Mapping[str, Any], split: str, n: int) -> Path | None:
    """The cache folder of n synthetic images of a split when its set is complete, else None."""
    from pifhands.synthetic import writer

    data = _data(config)
    out = synthetic_cache(config, split, n)
    complete = writer.is_complete(out, n, seed=_synthetic_seed(data), preset=data["synthetic_preset"],
                                  split=split)
    return out if complete else None


def synthetic_records(config: Mapping[str, Any], split: str, n: int, workers: int | None = None,
                      progress: bool = True) -> list[Record]:
    """Write (once, cached) and read back n synthetic images of the recipe's preset.

    A cache folder counts only once its set is complete (`pifhands.synthetic.writer.is_complete`);
    an interrupted render is rendered again. `workers` render processes (None: the recipe's
    `data.synthetic_workers`, else one per CPU); `progress` shows the render's progress bar.
    """
    try:
        from pifhands.synthetic import writer
    except ImportError as exc:
        raise UserError(f"the synthetic world is not available: {exc}") from None
    data = _data(config)
    preset, seed, model = data["synthetic_preset"], _synthetic_seed(data), config["model"]
    out = synthetic_cache(config, split, n)
    if complete_synthetic_cache(config, split, n) is None:
        workers = data["synthetic_workers"] if workers is None else workers
        LOG.info("rendering %d synthetic %s images (%s) to %s", n, split, preset, out)
        writer.write_synthetic(out, n_images=n, seed=seed, preset=preset, split=split, progress=progress,
                               workers=None if workers is None else int(workers))
    written = written_model(model)
    samples = samples_from_coco(json.loads((out / "annotations" / f"{written}.json").read_text()), model=written)
    if written != get_model(model).name:
        samples = select_keypoints(samples, model)
    return [(str(out / "images" / s.file_name), s) for s in samples]


def written_model(model: str) -> str:
    """The model among those the synthetic writer stores whose annotations serve `model`: itself, or
    the first whose keypoint names include all of its names (cut down by `select_keypoints`)."""
    from pifhands.synthetic.scene import MODELS

    km = get_model(model)
    if km.name in MODELS:
        return km.name
    for name in MODELS:
        if set(km.keypoints) <= set(get_model(name).keypoints):
            return name
    raise UserError(f"the synthetic world has no annotations that hold every keypoint of model {km.name!r}")


def dataset_records(config: Mapping[str, Any], split: str, n: int | None = None, *,
                    progress: bool = True) -> list[Record]:
    dataset = config["dataset"]
    if dataset == "synthetic":
        return synthetic_records(config, split, int(n or _data(config)["train_images"]), progress=progress)
    data = _data(config)
    strategy = data["strategy"]
    if "+" in dataset or strategy != "default":
        from pifhands.masking import MaskConfig, load_training_records

        return load_training_records(dataset, data["root"], config["model"], split,
                                     strategy=strategy, weights=data["dataset_weights"],
                                     mask_config=MaskConfig.from_dict(merged_config(config)["masking"]),
                                     n=n, mpii_folder=data["mpii_folder"])
    root = Path(data["root"])
    path = root / dataset
    if not path.exists():
        raise UserError(f"dataset {dataset!r} not found: {path} does not exist. Put the data there "
                        f"(see datasets/README.md), set data.root to the folder that holds it, or train on "
                        f"the generated world (dataset 'synthetic')")
    try:
        from pifhands.datasets import registry as sources  # noqa: F401  (the adapters of the real datasets)
        load = getattr(sources, "load_records")
    except (ImportError, AttributeError):
        raise UserError(f"no adapter can read dataset {dataset!r} yet; train on dataset 'synthetic'") from None
    return list(load(dataset, path, config["model"], split))[: n or None]
