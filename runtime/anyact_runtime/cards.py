"""The model cards, typed: each shipped graph has a JSON card beside it, written by its exporter in
``export/anyact_export/`` through the classes here and read by the runtime through them, so this
module is the one schema of the cards (and the one place that parses or writes them).

* :class:`BaseCard` — ``models/base/base.json`` (``make export``): the sampler's configuration;
* :class:`HeadCard` — ``models/vfe/{human,animal}.json`` (``make export-vfe``): a keypoint head;
* :class:`BlazePoseCard` — ``models/vfe/blazepose.json`` (``make blazepose``);
* :class:`TextEncoderCard` — ``models/text_encoder/text_encoder.json`` (``anyact_export.text_encoder``).

``models/condition/condition.json`` (``make export-condition``) has no class: the runtime reads
nothing from it (the cue graph's inputs are fixed by :mod:`anyact_runtime.cue.layout`); its exporter
and ``anyact_export.compact`` write it with :func:`write_card` like the others.

Each card keeps the whole JSON object as ``raw`` (provenance, training and evaluation records)
beside the typed fields the runtime uses. ``from_dict`` / ``load`` read a card; a card missing a
field the runtime needs (or holding one of the wrong type) raises :class:`CardError` naming the
field. ``to_dict`` merges the typed fields back into ``raw`` (a value ``raw`` already holds, as
the same number or list, is left as written), ``write`` writes that and reads it back, so a card
the runtime could not read fails when it is exported, not when it is used.
"""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from pathlib import Path

from .errors import AnyActError

__all__ = ["CardError", "BaseCard", "HeadCard", "DEFAULT_CROP_MARGIN", "BlazePoseCard", "TextEncoderCard", "CARD_TYPES",
           "read_card", "write_card", "card_type"]


class CardError(AnyActError, KeyError):
    """A model card missing a field the runtime needs, or holding one it cannot read (a
    ``KeyError`` too, for the callers that looked fields up by hand)."""

    def __str__(self) -> str:  # KeyError's str() would quote the message
        return str(self.args[0]) if self.args else ""


def read_card(path: str | Path) -> dict:
    """The JSON object of a card file (untyped: :func:`card_type` gives the class of a file name)."""
    path = Path(path)
    try:
        card = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as e:
        raise CardError(f"{path}: not a JSON model card ({e})") from None
    if not isinstance(card, dict):
        raise CardError(f"{path}: a model card is a JSON object, got {type(card).__name__}")
    return card


def card_text(card: dict) -> str:
    """The one way cards are written: JSON indented by one, UTF-8, ending with a newline."""
    return json.dumps(card, indent=1, ensure_ascii=False) + "\n"


def write_card(path: str | Path, card: dict) -> dict:
    """Write ``card`` (a dict) to ``path``; where the file name has a typed class
    (:data:`CARD_TYPES`), the card must read into it first (else :class:`CardError`, nothing is
    written). Returns ``card``."""
    path = Path(path)
    cls = card_type(path)
    if cls is not None:
        return cls.from_dict(card, where=str(path)).write(path).raw
    path.write_text(card_text(card), encoding="utf-8")
    return card


def _lookup(card: dict, key: str, kind: str):
    """``card[a][b]...`` for ``key`` = ``"a.b"``, or :class:`CardError` naming the missing field."""
    node = card
    for i, part in enumerate(key.split(".")):
        if not isinstance(node, dict) or part not in node:
            where = ".".join(key.split(".")[:i]) or "the card"
            raise CardError(f"{kind}: the card lacks the required field {key!r} (not in {where})")
        node = node[part]
    return node


def _typed(value, conv, key: str, kind: str):
    try:
        if conv in (int, float) and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise TypeError
        out = conv(value)
    except (TypeError, ValueError):
        raise CardError(f"{kind}: the card's field {key!r} must be {_WHAT[conv]}, got {value!r:.60}") from None
    if conv is int and out != value:
        raise CardError(f"{kind}: the card's field {key!r} must be an integer, got {value!r:.60}")
    return out


def _names(value) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise TypeError
    return tuple(value)


_WHAT = {int: "an integer", float: "a number", _names: "a list of names"}


def _field(card: dict, key: str, conv, kind: str, default=...):
    if default is not ... and not _has(card, key):
        return default
    return _typed(_lookup(card, key, kind), conv, key, kind)


def _has(card: dict, key: str) -> bool:
    node = card
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return False
        node = node[part]
    return True


def _put(card: dict, key: str, value) -> None:
    """Set ``card[a][b]...`` unless it already holds an equal value (kept as written: 4 stays 4,
    not 4.0)."""
    *parents, last = key.split(".")
    node = card
    for part in parents:
        node = node.setdefault(part, {})
    if last not in node or node[last] != value:
        node[last] = value


class _Card:
    """What every card class shares: ``raw``, ``load``, ``to_dict``, ``write``."""
    raw: dict

    @classmethod
    def from_dict(cls, card: dict, where: str | None = None):
        raise NotImplementedError

    @classmethod
    def load(cls, path: str | Path):
        return cls.from_dict(read_card(path), where=str(path))

    def _fields(self) -> dict:
        """The typed fields as JSON values, by dotted key (only those to write)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        """``raw`` (a deep copy) with the typed fields merged in."""
        out = copy.deepcopy(self.raw)
        for key, value in self._fields().items():
            _put(out, key, value)
        return out

    def write(self, path: str | Path):
        """Write :meth:`to_dict` to ``path`` and read it back (it must give this card); returns the
        card as read back (its ``raw`` is what was written)."""
        path = Path(path)
        text = card_text(self.to_dict())
        back = type(self).from_dict(json.loads(text), where=str(path))
        if back != self:
            raise CardError(f"{path}: the {type(self).__name__} does not read back as written ({back} != {self})")
        path.write_text(text, encoding="utf-8")
        return back


def _kind(cls, where: str | None) -> str:
    return f"{where} ({cls.__name__})" if where else cls.__name__


@dataclass(frozen=True)
class BaseCard(_Card):
    """The base generator's card: codebook size, RVQ depth, transformer window, token stride."""
    num_codes: int
    num_quantizers: int
    max_tokens: int
    downsample: int
    residual_layers: int  # the residual layers sampled by default (``sampling.residual_layers``)
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict, where: str | None = None) -> BaseCard:
        k = _kind(cls, where)
        num_quantizers = _field(card, "config.num_quantizers", int, k)
        return cls(num_codes=_field(card, "config.num_codes", int, k), num_quantizers=num_quantizers,
                   max_tokens=_field(card, "config.max_tokens", int, k),
                   downsample=_field(card, "config.downsample", int, k),
                   residual_layers=_field(card, "sampling.residual_layers", int, k, default=num_quantizers - 1),
                   raw=card)

    def _fields(self) -> dict:
        out = {"config.num_codes": self.num_codes, "config.num_quantizers": self.num_quantizers,
               "config.max_tokens": self.max_tokens, "config.downsample": self.downsample}
        if _has(self.raw, "sampling.residual_layers") or self.residual_layers != self.num_quantizers - 1:
            out["sampling.residual_layers"] = self.residual_layers
        return out


DEFAULT_CROP_MARGIN = 1.35  # a head card without crop_margin (cards before session 12)


@dataclass(frozen=True)
class HeadCard(_Card):
    """A learned keypoint head's card: input size, heatmap stride, keypoint names in order, and
    ``crop_margin``: the side of the square crop the runtime feeds the head over the extent of its
    confident keypoints. It is measured on the head's own training renders
    (``python -m anyact_training.synth.framing``: 1 / the median extent of the visible keypoints
    over the image side), so a crop frames the character as the head was trained to see it; a card
    that does not say gets :data:`DEFAULT_CROP_MARGIN`, the value used before it was measured."""
    input_size: int
    stride: float
    keypoints: tuple[str, ...]
    crop_margin: float = DEFAULT_CROP_MARGIN
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict, where: str | None = None) -> HeadCard:
        k = _kind(cls, where)
        margin = _field(card, "crop_margin", float, k, default=DEFAULT_CROP_MARGIN)
        if not 1.0 <= margin <= 4.0:
            raise CardError(f"{k}: crop_margin must lie in [1, 4] (a crop at least the keypoints' extent), got {margin}")
        return cls(input_size=_field(card, "input_size", int, k), stride=_field(card, "stride", float, k),
                   keypoints=_field(card, "keypoints", _names, k), crop_margin=margin, raw=card)

    def _fields(self) -> dict:
        out = {"input_size": self.input_size, "stride": self.stride, "keypoints": list(self.keypoints)}
        if self.crop_margin != DEFAULT_CROP_MARGIN or "crop_margin" in self.raw:
            out["crop_margin"] = self.crop_margin
        return out


@dataclass(frozen=True)
class BlazePoseCard(_Card):
    """The BlazePose graph's card: the names of its COCO-17 mapping (may be empty)."""
    coco17_names: tuple[str, ...] = ()
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict, where: str | None = None) -> BlazePoseCard:
        return cls(coco17_names=_field(card, "coco17_names", _names, _kind(cls, where), default=()), raw=card)

    def _fields(self) -> dict:
        return {"coco17_names": list(self.coco17_names)} if self.coco17_names or "coco17_names" in self.raw else {}


@dataclass(frozen=True)
class TextEncoderCard(_Card):
    """The text encoder's card: its maximum token length (``None`` where the card does not say)."""
    max_length: int | None = None
    raw: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_dict(cls, card: dict, where: str | None = None) -> TextEncoderCard:
        return cls(max_length=_field(card, "max_length", int, _kind(cls, where), default=None), raw=card)

    def _fields(self) -> dict:
        return {} if self.max_length is None else {"max_length": self.max_length}


# the typed class of each card file name (models/<kind>/<name>); condition.json has none
CARD_TYPES: dict[str, type[_Card]] = {"base.json": BaseCard, "human.json": HeadCard, "animal.json": HeadCard,
                                      "blazepose.json": BlazePoseCard, "text_encoder.json": TextEncoderCard}


def card_type(path: str | Path) -> type[_Card] | None:
    """The typed class of a card file (by its name, :data:`CARD_TYPES`), None if it has none."""
    return CARD_TYPES.get(Path(path).name)
