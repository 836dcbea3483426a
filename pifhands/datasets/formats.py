"""The registry of on-disk annotation formats: each reader module registers its readers here.

    >>> from pifhands.datasets.registry import FORMATS
    >>> FORMATS["coco-wholebody"].datasets
    ('coco-wholebody',)

A reader is a function (path, **options) -> list[RawImage]; `register_format` adds it under a
format name with the datasets it serves. Importing `pifhands.datasets.readers` imports every
reader module, and so fills `FORMATS`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from pifhands.datasets.records import RawImage


@dataclass(frozen=True)
class FormatSpec:
    """One on-disk layout: its reader (path, **options) -> list[RawImage] and the datasets it serves."""

    name: str
    reader: Callable[..., list[RawImage]]
    datasets: tuple[str, ...]
    description: str
    is_dir: bool = False


FORMATS: dict[str, FormatSpec] = {}


def register_format(name: str, datasets: tuple[str, ...], description: str, is_dir: bool = False
                    ) -> Callable[[Callable[..., list[RawImage]]], Callable[..., list[RawImage]]]:
    """Decorator adding a reader to `FORMATS`."""
    def wrap(reader: Callable[..., list[RawImage]]) -> Callable[..., list[RawImage]]:
        FORMATS[name] = FormatSpec(name, reader, datasets, description, is_dir)
        return reader
    return wrap
