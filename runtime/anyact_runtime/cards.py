"""The model cards the runtime reads, typed: each shipped graph has a JSON card beside it (written by
its exporter in ``export/anyact_export/``); this is the one place that parses them.

* :class:`BaseCard` — ``models/base/base.json`` (``make export``): the sampler's configuration;
* :class:`HeadCard` — ``models/vfe/{human,animal}.json`` (``make export-vfe``): a keypoint head;
* :class:`BlazePoseCard` — ``models/vfe/blazepose.json`` (``make blazepose``);
* :class:`TextEncoderCard` — ``models/text_encoder/text_encoder.json`` (``anyact_export.text_encoder``).

Each keeps the whole card as ``raw`` (provenance, training and evaluation records) beside the typed
fields the runtime uses. A card missing a field the runtime needs raises ``KeyError`` naming it.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BaseCard", "HeadCard", "BlazePoseCard", "TextEncoderCard", "read_card"]


def read_card(path: str | Path) -> dict:
    """The JSON object of a card file."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


@dataclass(frozen=True)
class BaseCard:
    """The base generator's card: codebook size, RVQ depth, transformer window, token stride."""
    num_codes: int
    num_quantizers: int
    max_tokens: int
    downsample: int
    residual_layers: int  # the residual layers sampled by default (``sampling.residual_layers``)
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict) -> BaseCard:
        cfg = card["config"]
        num_quantizers = int(cfg["num_quantizers"])
        return cls(num_codes=int(cfg["num_codes"]), num_quantizers=num_quantizers, max_tokens=int(cfg["max_tokens"]),
                   downsample=int(cfg["downsample"]),
                   residual_layers=int(card.get("sampling", {}).get("residual_layers", num_quantizers - 1)), raw=card)

    @classmethod
    def load(cls, path: str | Path) -> BaseCard:
        return cls.from_dict(read_card(path))


@dataclass(frozen=True)
class HeadCard:
    """A learned keypoint head's card: input size, heatmap stride, keypoint names in order."""
    input_size: int
    stride: float
    keypoints: tuple[str, ...]
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict) -> HeadCard:
        return cls(input_size=int(card["input_size"]), stride=float(card["stride"]),
                   keypoints=tuple(card["keypoints"]), raw=card)

    @classmethod
    def load(cls, path: str | Path) -> HeadCard:
        return cls.from_dict(read_card(path))


@dataclass(frozen=True)
class BlazePoseCard:
    """The BlazePose graph's card: the names of its COCO-17 mapping (may be empty)."""
    coco17_names: tuple[str, ...]
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict) -> BlazePoseCard:
        return cls(coco17_names=tuple(card.get("coco17_names", ())), raw=card)

    @classmethod
    def load(cls, path: str | Path) -> BlazePoseCard:
        return cls.from_dict(read_card(path))


@dataclass(frozen=True)
class TextEncoderCard:
    """The text encoder's card: its maximum token length (``None`` where the card does not say)."""
    max_length: int | None
    raw: dict = field(repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict) -> TextEncoderCard:
        return cls(max_length=int(card["max_length"]) if "max_length" in card else None, raw=card)

    @classmethod
    def load(cls, path: str | Path) -> TextEncoderCard:
        return cls.from_dict(read_card(path))
