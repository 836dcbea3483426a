"""Training recipes: where they live, how they are read and overridden, and typed views of them.

    >>> recipe = Recipe.from_config(load_recipe("hand"))
    >>> recipe.optim.lr, recipe.fields.stride                                   # doctest: +SKIP
    (0.002, 8)
    >>> decoder_config(load_recipe("hand"), "mpii-nzl").seed_threshold          # doctest: +SKIP
    0.01

A recipe (`configs/<model>.json`, shipped in the wheel as `pifhands/configs`) overrides
`default_config()`; overrides (`a.b.c=value`, from the command line) override the recipe. The
merged dict is what the JSON-lines log and every checkpoint store. `Recipe.from_config` gives a
frozen, typed view of each section; the decoder thresholds are resolved by one function
(`pifhands.inference.thresholds.resolve_decoder_config`: overrides > `decoder.<dataset>` >
`decoder.default` > `DecoderConfig()`), which `decoder_config` applies to a recipe. Making the view
checks every value's range (`validate_recipe`), so a value given by a flag, `--set`, a recipe file or a
checkpoint's stored recipe meets one rule.

Every default lives here once: in the settings dataclasses, which `default_config()` serialises.
`merged_config` gives the dict a run stores (retired settings of older recipes dropped), and
`resumed_config` a resumed run's recipe with the values given again and what they changed.
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import asdict, dataclass, field, fields as dataclass_fields
from pathlib import Path
from typing import Any, Mapping

from pifhands.decoder import DecoderConfig
from pifhands.errors import UserError
from pifhands.fields.meta import FieldConfig
from pifhands.handzoom.config import ZoomConfig
from pifhands.inference.thresholds import recipe_decoder_settings, resolve_decoder_config, stored_decoder_config
from pifhands.masking import MaskConfig
from pifhands.network.heads import HeadConfig
from pifhands.network.losses import LossConfig
from pifhands.network.model import NetworkConfig
from pifhands.training.augment import AugmentConfig


# ---- where recipes live -------------------------------------------------------------------------
def _config_dir() -> Path:
    """The recipes: inside an installed wheel (pifhands/configs), else configs/ of a source checkout."""
    package = Path(__file__).resolve().parents[1]
    shipped = package / "configs"
    return shipped if shipped.is_dir() else package.parent / "configs"


CONFIG_DIR = _config_dir()


def recipe_file(model: str) -> Path:
    """The recipe file of a keypoint model (it may not exist)."""
    return CONFIG_DIR / f"{Path(model).stem}.json"


def read_recipe(model: str) -> dict[str, Any]:
    """The raw recipe of a keypoint model ({} when there is none)."""
    path = recipe_file(model)
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


# ---- typed views ------------------------------------------------------------------------------
def _plain(value: Any) -> Any:
    """Tuples as lists, recursively (what a JSON round trip gives)."""
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _section(cls, name: str, data: Mapping[str, Any] | None):
    """A frozen settings dataclass from a recipe section; unknown keys are an error."""
    data = dict(data or {})
    known = {f.name for f in dataclass_fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserError(f"recipe section {name!r} has unknown keys {', '.join(unknown)}; "
                        f"known: {', '.join(sorted(known))}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


@dataclass(frozen=True)
class OptimSettings:
    """The `optim` section: optimiser, learning-rate schedule, clipping, EMA, mixed precision."""

    optimizer: str = "adamw"
    lr: float = 2e-3
    momentum: float = 0.9
    nesterov: bool = True
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    schedule: str = "cosine"  # over the run's budget: see pifhands.training.plan.RunPlan.progress
    step_milestones: tuple[float, ...] = (0.7, 0.9)
    step_gamma: float = 0.1
    min_lr_ratio: float = 0.02
    clip_grad_norm: float = 5.0
    ema_decay: float = 0.0
    amp: bool | str = True  # true: float16 on CUDA only; "fp16", "bf16" (also on CPUs); false: off

    def to_dict(self) -> dict[str, Any]:
        return _plain(asdict(self))


@dataclass(frozen=True)
class TrainSettings:
    """The `train` section: length, batch, workers, seed, checkpoints, logging, validation, device,
    and the settings of several processes (`pifhands.training.distributed`)."""

    epochs: int = 10
    batch_size: int = 8  # the global batch: split over the processes of a torchrun run
    workers: int = 1
    seed: int = 0
    max_minutes: float | None = None
    max_steps: int | None = None
    checkpoint_every: int = 0
    keep_epochs: int = 0          # epoch<N>.pt files kept (the newest N); 0: none
    log_every: int = 10
    val_images: int = 50
    val_every: int = 1
    threads: int | None = None
    device: str = "auto"
    channels_last: bool = False   # NHWC weights and inputs (faster convolutions on recent GPUs)
    pin_memory: bool = True       # page-locked batches (CUDA only)
    sync_batchnorm: bool = False  # BatchNorm statistics over all processes (GPU processes only)
    dist_backend: str = "auto"    # auto: nccl on GPUs, gloo on CPUs

    def to_dict(self) -> dict[str, Any]:
        return _plain(asdict(self))


@dataclass(frozen=True)
class NetworkSettings:
    """The `network` section: backbone (and its options), head, pretrained weights."""

    backbone: str = "compact"
    backbone_options: Mapping[str, Any] = field(default_factory=dict)
    head: HeadConfig = HeadConfig()
    pretrained: str | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "NetworkSettings":
        d = dict(data)
        head = _section(HeadConfig, "network.head", d.pop("head", None))
        view = _section(cls, "network", {k: v for k, v in d.items()})
        return NetworkSettings(view.backbone, dict(view.backbone_options or {}), head, view.pretrained)

    @property
    def network_config(self) -> NetworkConfig:
        """The architecture the network is built with (everything but the pretrained weights)."""
        return NetworkConfig(self.backbone, dict(self.backbone_options), self.head)

    def to_dict(self) -> dict[str, Any]:
        return {"backbone": self.backbone, "backbone_options": dict(self.backbone_options),
                "head": self.head.to_dict(), "pretrained": self.pretrained}


@dataclass(frozen=True)
class ZoomSettings:
    """The `hand_zoom` section: whether a run trains a zoom network, its share of the run's budget,
    and the zoom network's own settings (`pifhands.handzoom.config.ZoomConfig`, kept flat in the recipe).

    `share` is the fraction of `train.max_minutes` that trains the zoom network; a run without a
    time limit gives it `steps` steps, or (None) `step_ratio` zoom steps per scene step in the
    same share, so that a run counted in epochs splits its time about as a timed run does (the
    zoom network runs about 6 steps in the time of one scene step at the recipes' batch sizes).
    """

    enabled: bool = False
    share: float = 0.4
    steps: int | None = None
    step_ratio: float = 6.0
    config: ZoomConfig = ZoomConfig()

    def __post_init__(self) -> None:
        if not 0.0 < float(self.share) < 1.0:
            raise UserError(f"hand_zoom.share must lie strictly between 0 and 1, not {self.share}")
        if self.steps is not None and int(self.steps) < 1:
            raise UserError(f"hand_zoom.steps must be a positive number of steps (or null), not {self.steps}")
        if float(self.step_ratio) <= 0:
            raise UserError(f"hand_zoom.step_ratio must be positive, not {self.step_ratio}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "ZoomSettings":
        d = dict(data or {})
        own = {f.name for f in dataclass_fields(cls)} - {"config"}
        plan = {k: d.pop(k) for k in list(d) if k in own}
        try:
            zoom = ZoomConfig.from_dict(d)
        except (TypeError, ValueError) as exc:
            raise UserError(f"recipe section hand_zoom: {exc}") from None
        return cls(config=zoom, **plan)

    def to_dict(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "share": self.share, "steps": self.steps, "step_ratio": self.step_ratio,
                **self.config.to_dict()}


@dataclass(frozen=True)
class DecoderSection:
    """The `decoder` section: threshold sets by dataset, `default` the fallback."""

    default: Mapping[str, Any] = field(default_factory=dict)
    datasets: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "DecoderSection":
        d = dict(data or {})
        return cls(dict(d.pop("default", {})), {k: dict(v) for k, v in d.items()})

    def validate(self) -> None:
        """Every set's keys known to the decoder (`DecoderConfig`) and its confidences in [0, 1]."""
        from pifhands.inference.thresholds import as_decoder_config

        for name, values in {"default": self.default, **self.datasets}.items():
            if not isinstance(values, Mapping):
                raise UserError(f"decoder.{name} must be a set of decoder settings, not {values!r}")
            try:
                as_decoder_config(values)
            except (TypeError, ValueError) as exc:
                raise UserError(f"decoder.{name}: {exc}") from None
            for key in DECODER_FRACTIONS:
                if key in values and values[key] is not None:
                    _number_in(f"decoder.{name}.{key}", values[key], 0.0, 1.0)

    def _recipe(self) -> dict[str, Any]:
        return {"decoder": {"default": dict(self.default), **{k: dict(v) for k, v in self.datasets.items()}}}

    def settings(self, dataset: str | None = None) -> dict[str, Any]:
        """`default` updated by the dataset's set."""
        return recipe_decoder_settings(self._recipe(), dataset)

    def config(self, dataset: str | None = None, overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
        """The decoder settings in force (see `pifhands.inference.thresholds`)."""
        return resolve_decoder_config(self._recipe(), dataset, overrides)


@dataclass(frozen=True)
class Recipe:
    """A typed view of a merged recipe (`load_recipe`, or a checkpoint's stored configuration)."""

    model: str
    dataset: str
    data: Mapping[str, Any]
    network: NetworkSettings
    fields: FieldConfig
    loss: LossConfig
    augment: AugmentConfig
    optim: OptimSettings
    train: TrainSettings
    masking: MaskConfig
    decoder: DecoderSection
    hand_zoom: ZoomSettings
    #: the merged recipe this view was made of (what logs and checkpoints store)
    config: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_config(cls, config: "Mapping[str, Any] | Recipe") -> "Recipe":
        """The view of `config` over the defaults (sections it lacks take `default_config()`'s), every value
        checked (`validate_recipe`: a `UserError` names the key, the value and its range)."""
        if isinstance(config, Recipe):
            return config
        c = merged_config(config)
        recipe = cls(str(c["model"]), str(c["dataset"]), dict(c["data"]), NetworkSettings.from_dict(c["network"]),
                   field_config(c), loss_config(c), augment_config(c), _section(OptimSettings, "optim", c["optim"]),
                   _section(TrainSettings, "train", c["train"]), MaskConfig.from_dict(c["masking"]),
                   DecoderSection.from_dict(c["decoder"]), ZoomSettings.from_dict(c["hand_zoom"]), c)
        validate_recipe(recipe)
        return recipe


# ---- the one validator -------------------------------------------------------------------------
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _positive_int(key: str, value: Any, *, optional: bool = False) -> None:
    if optional and value is None:
        return
    if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
        raise UserError(f"{key} must be a positive integer{' (or null)' if optional else ''}, not {value!r}")


def _nonnegative_int(key: str, value: Any) -> None:
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
        raise UserError(f"{key} must be an integer of 0 or more, not {value!r}")


def _number_in(key: str, value: Any, low: float, high: float, *, low_open: bool = False, high_open: bool = False,
               optional: bool = False) -> None:
    """`value` a finite number in [low, high] (an open end where asked; inf: unbounded)."""
    if optional and value is None:
        return
    ok = _is_number(value) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if ok:
        return
    if math.isinf(high):
        what = f"a finite number {'above' if low_open else 'of at least'} {low:g}"
        what = {"a finite number above 0": "a finite positive number",
                "a finite number of at least 0": "a finite number of 0 or more"}.get(what, what)
    elif (low, high, low_open, high_open) == (0.0, 1.0, False, False):
        what = "a number from 0 to 1"
    else:
        what = f"a number in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    raise UserError(f"{key} must be {what}{' (or null)' if optional else ''}, not {value!r}")


#: the decoder settings that are confidences (each in [0, 1]), in every set of the `decoder` section
DECODER_FRACTIONS = ("seed_threshold", "instance_threshold", "keypoint_threshold", "cif_threshold", "caf_threshold")


def validate_recipe(recipe: "Recipe") -> None:
    """Every value of a typed recipe checked against its allowed range: the one rule, whichever road a value
    came by (a flag, `--set`, a recipe file, a checkpoint's stored recipe). A `UserError` names the dotted key,
    the value and what is allowed."""
    t, o, a, lo, f = recipe.train, recipe.optim, recipe.augment, recipe.loss, recipe.fields
    d = recipe.data
    # train
    for key in ("epochs", "batch_size"):
        _positive_int(f"train.{key}", getattr(t, key))
    _positive_int("train.max_steps", t.max_steps, optional=True)
    _positive_int("train.threads", t.threads, optional=True)
    for key in ("workers", "checkpoint_every", "keep_epochs", "val_images", "log_every", "val_every"):
        _nonnegative_int(f"train.{key}", getattr(t, key))
    _number_in("train.max_minutes", t.max_minutes, 0.0, math.inf, low_open=True, optional=True)
    # optim
    _number_in("optim.lr", o.lr, 0.0, math.inf, low_open=True)
    for key in ("momentum", "min_lr_ratio"):
        _number_in(f"optim.{key}", getattr(o, key), 0.0, 1.0)
    _number_in("optim.step_gamma", o.step_gamma, 0.0, math.inf)
    _number_in("optim.ema_decay", o.ema_decay, 0.0, 1.0, high_open=True)
    _number_in("optim.weight_decay", o.weight_decay, 0.0, math.inf)
    _number_in("optim.clip_grad_norm", o.clip_grad_norm, 0.0, math.inf)
    _nonnegative_int("optim.warmup_steps", o.warmup_steps)
    for i, m in enumerate(o.step_milestones):
        _number_in(f"optim.step_milestones[{i}]", m, 0.0, 1.0)
    # augment
    _positive_int("augment.crop_size", a.crop_size)
    _number_in("augment.base_scale", a.base_scale, 0.0, math.inf, low_open=True)
    if len(a.scale_range) != 2:
        raise UserError(f"augment.scale_range must be two numbers [low, high], not {list(a.scale_range)!r}")
    for i, s in enumerate(a.scale_range):
        _number_in(f"augment.scale_range[{i}]", s, 0.0, math.inf, low_open=True)
    if a.scale_range[0] > a.scale_range[1]:
        raise UserError(f"augment.scale_range must be [low, high] with low <= high, not {list(a.scale_range)!r}")
    _number_in("augment.rotate_degrees", a.rotate_degrees, 0.0, 180.0)
    for key in ("flip_probability", "crop_bias", "blur_probability"):
        _number_in(f"augment.{key}", getattr(a, key), 0.0, 1.0)
    _number_in("augment.jitter", a.jitter, 0.0, math.inf)
    # loss: (confidence, regression, scale) weights of each field
    for key in ("cif_weights", "caf_weights"):
        weights = getattr(lo, key)
        if len(weights) != 3:
            raise UserError(f"loss.{key} must be three weights [confidence, regression, scale], "
                            f"not {list(weights)!r}")
        for i, w in enumerate(weights):
            _number_in(f"loss.{key}[{i}]", w, 0.0, math.inf)
    for key in ("focal_gamma", "background_weight", "position_l1"):
        _number_in(f"loss.{key}", getattr(lo, key), 0.0, math.inf)
    # fields
    _positive_int("fields.stride", f.stride)
    for key in ("cif_radius", "caf_radius", "min_scale"):
        _number_in(f"fields.{key}", getattr(f, key), 0.0, math.inf, low_open=True)
    _number_in("fields.caf_trim", f.caf_trim, 0.0, 0.5, high_open=True)
    # data
    _positive_int("data.train_images", d.get("train_images"))
    _positive_int("data.synthetic_workers", d.get("synthetic_workers"), optional=True)
    # hand zoom: its plan settings check themselves (`ZoomSettings.__post_init__`)
    # decoder: every threshold set, checked as the decoder reads it
    recipe.decoder.validate()


# ---- defaults, reading, overrides --------------------------------------------------------------
def default_config() -> dict[str, Any]:
    """The built-in recipe that every recipe file overrides."""
    return {
        "model": "hand",
        "dataset": "synthetic",
        "data": {"root": "datasets", "synthetic_preset": "bench", "train_images": 2000,
                 "synthetic_seed": None, "cache_dir": None, "synthetic_workers": None,
                 "strategy": "default", "dataset_weights": None, "mpii_folder": None},
        "network": NetworkSettings().to_dict(),
        "fields": FieldConfig().to_dict(),
        "loss": LossConfig().to_dict(),
        "augment": AugmentConfig().to_dict(),
        "optim": OptimSettings().to_dict(),
        "train": TrainSettings().to_dict(),
        "decoder": {"default": {"seed_threshold": 0.2, "instance_threshold": 0.15, "keypoint_threshold": 0.15}},
        "masking": MaskConfig().to_dict(),
        "hand_zoom": ZoomSettings().to_dict(),
    }


#: settings that earlier versions stored and this one no longer has (read from older checkpoints and dropped):
#: `optim.schedule_clock` (the run's plan decides the schedule's clock, `pifhands.training.plan`)
RETIRED = {"optim": ("schedule_clock",)}


def merged_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """`config` over `default_config()`, without retired settings: the JSON-clean dict a run stores."""
    c = deep_merge(default_config(), json.loads(json.dumps(config)))
    for section, keys in RETIRED.items():
        for key in keys:
            c.get(section, {}).pop(key, None)
    return c


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with `update` merged in, section by section (copies; neither input changes)."""
    out = copy.deepcopy(dict(base))
    for k, v in update.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def recipe_path(name: str) -> Path:
    """A recipe's file: a JSON path as given, else `configs/<name>.json`."""
    p = Path(name)
    if p.suffix == ".json" or p.is_file():
        return p
    return CONFIG_DIR / f"{name}.json"


def load_recipe(name_or_path: str | None) -> dict[str, Any]:
    """Defaults merged with a recipe (a name in configs/ or a JSON path); None: defaults only."""
    config = default_config()
    if name_or_path is None:
        return config
    p = recipe_path(name_or_path)
    if not p.is_file():
        raise UserError(f"no recipe {p}; recipes: {', '.join(sorted(q.stem for q in CONFIG_DIR.glob('*.json')))}")
    try:
        recipe = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"recipe {p} is not valid JSON: {exc}") from None
    recipe.pop("_comment", None)
    return deep_merge(config, recipe)


def parse_value(text: str) -> Any:
    """A JSON value, else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def set_path(config: dict[str, Any], dotted: str, value: Any) -> None:
    """Set `a.b.c = value`; the path must exist (catches typos) unless its parent is free-form."""
    keys = dotted.split(".")
    node = config
    for k in keys[:-1]:
        if not isinstance(node.get(k), dict):
            raise UserError(f"override {dotted}: {k!r} is not a section of the configuration")
        node = node[k]
    free_form = keys[0] in ("decoder",) or keys[-2:-1] == ["backbone_options"]
    if keys[-1] not in node and not free_form:
        raise UserError(f"override {dotted}: unknown key {keys[-1]!r}; known: {', '.join(sorted(node))}")
    node[keys[-1]] = value


def apply_overrides(config: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    """Apply `KEY=VALUE` assignments (dotted keys, JSON values) to `config` in place; returns it."""
    for item in assignments or []:
        if "=" not in item:
            raise UserError(f"an override is KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        set_path(config, key.strip(), parse_value(value))
    return config


# ---- the sections the trainer reads -------------------------------------------------------------
def augment_config(config: Mapping[str, Any]) -> AugmentConfig:
    return AugmentConfig.from_dict(config["augment"])


def field_config(config: Mapping[str, Any]) -> FieldConfig:
    """The encoder's constants; their stride must be the network head's (targets and outputs share one grid)."""
    fields = FieldConfig(**config["fields"])
    head_stride = ((config.get("network") or {}).get("head") or {}).get("stride")
    if head_stride is not None and int(head_stride) != fields.stride:
        raise UserError(f"fields.stride ({fields.stride}) differs from network.head.stride ({head_stride}): "
                        f"the targets must lie on the network's field grid; set both, e.g. "
                        f"fields.stride={head_stride} and network.head.stride={head_stride}")
    return fields


def loss_config(config: Mapping[str, Any]) -> LossConfig:
    return LossConfig.from_dict(config["loss"])


# ---- decoder thresholds -------------------------------------------------------------------------
def decoder_settings(config: Mapping[str, Any], dataset: str | None = None) -> dict[str, Any]:
    """The recipe's decoder thresholds for a dataset (default: the config's own dataset), as a dict."""
    return recipe_decoder_settings(config, dataset or config.get("dataset", ""))


def decoder_config(config: Mapping[str, Any] | None, dataset: str | None = None,
                   overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
    """The decoder settings in force for a recipe and dataset (default: the config's own dataset, as a
    checkpoint storing it is decoded: `stored_decoder_config`), with overrides (None: not given) on top."""
    return stored_decoder_config(config, dataset, overrides)


def decoder_config_for(model: str, dataset: str | None = None,
                       overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
    """The decoder settings of a keypoint model's recipe file for a dataset, with overrides on top."""
    return resolve_decoder_config(read_recipe(model), dataset, overrides)


# ---- a resumed run's recipe ---------------------------------------------------------------------
#: recipe keys a resumed run cannot change (the checkpoint's weights are of this network)
FIXED_ON_RESUME = ("model", "network.backbone")


def get_path(config: Mapping[str, Any], dotted: str) -> Any:
    """The value at `a.b.c` (None where a key is missing)."""
    node: Any = config
    for k in dotted.split("."):
        node = node.get(k) if isinstance(node, Mapping) else None
    return node


def leaf_keys(config: Mapping[str, Any], prefix: str = "") -> list[str]:
    """The dotted keys of every value that is not a non-empty section."""
    out: list[str] = []
    for k, v in config.items():
        key = f"{prefix}{k}"
        out += leaf_keys(v, key + ".") if isinstance(v, Mapping) and v else [key]
    return out


def changed_values(old: Mapping[str, Any], new: Mapping[str, Any]) -> dict[str, tuple[Any, Any]]:
    """key -> (old, new) for every leaf that differs."""
    changed = {}
    for key in sorted(set(leaf_keys(old)) | set(leaf_keys(new))):
        a, b = get_path(old, key), get_path(new, key)
        if a != b:
            changed[key] = (a, b)
    return changed


def resumed_config(saved: Mapping[str, Any], given: Mapping[str, Any],
                   overrides: list[str] | None = None) -> tuple[dict[str, Any], dict[str, tuple[Any, Any]]]:
    """A saved run's recipe with values given again (dotted key -> value, then `KEY=VALUE` overrides)
    applied; and the changed values (key -> (saved, new)). Changing the network (`FIXED_ON_RESUME`) is refused."""
    base = merged_config(saved)  # keys added since the run was saved
    config = copy.deepcopy(base)
    for key, value in given.items():
        set_path(config, key, value)
    apply_overrides(config, list(overrides or []))
    changed = changed_values(base, config)
    for key in FIXED_ON_RESUME:
        if key in changed:
            raise UserError(f"--resume: the run was trained with {key} {changed[key][0]!r}, not {changed[key][1]!r}; "
                            f"drop that flag, or train the other network into a new --out")
    return config, changed
