"""The typed model cards (runtime/anyact_runtime/cards.py), the one schema that the exporters write
and the runtime reads (issue 12 §3): each card round-trips through ``to_dict`` / ``from_dict`` and
``write`` / ``load``; a card missing a field the runtime needs fails with an error naming the field,
at export time (``write``, ``write_card``) as at run time; every shipped card under models/ loads
into its typed class, and merging its typed fields back changes none of its JSON."""
from __future__ import annotations

import json

import pytest

from anyact_runtime.cards import (
    CARD_TYPES,
    BaseCard,
    BlazePoseCard,
    CardError,
    HeadCard,
    TextEncoderCard,
    card_type,
    read_card,
    write_card,
)
from anyact_runtime.cue.keypoint_sets import KEYPOINT_SETS
from anyact_runtime.errors import AnyActError
from anyact_runtime.resources import MODEL_KINDS, models_dir

CARDS = [
    BaseCard(num_codes=512, num_quantizers=6, max_tokens=50, downsample=4, residual_layers=0),
    BaseCard(num_codes=24, num_quantizers=3, max_tokens=12, downsample=4, residual_layers=2,
             raw={"name": "tiny", "config": {"fps": 20.0, "transformer": {"d_model": 32}}}),
    HeadCard(input_size=128, stride=4.0, keypoints=KEYPOINT_SETS["human"], raw={"kind": "human"}),
    BlazePoseCard(coco17_names=KEYPOINT_SETS["human"]),
    BlazePoseCard(),
    TextEncoderCard(max_length=128, raw={"name": "text_encoder", "dim": 384}),
    TextEncoderCard(),
]


def _shipped():
    return sorted(p for kind in MODEL_KINDS for p in (models_dir() / kind).glob("*.json"))


@pytest.mark.parametrize("card", CARDS, ids=lambda c: type(c).__name__)
def test_card_round_trips(card, tmp_path):
    d = card.to_dict()
    assert type(card).from_dict(d) == card
    assert json.loads(json.dumps(d)) == d  # plain JSON
    for key, value in card.raw.items():  # the provenance stays beside the typed fields
        if not isinstance(value, dict):
            assert d[key] == value
    path = tmp_path / "card.json"
    back = card.write(path)
    assert back == card and type(card).load(path) == card
    assert read_card(path) == d and path.read_text(encoding="utf-8").endswith("}\n")


def test_typed_fields_land_where_the_runtime_reads_them():
    d = CARDS[1].to_dict()
    assert d["config"] == {"fps": 20.0, "transformer": {"d_model": 32}, "num_codes": 24, "num_quantizers": 3,
                           "max_tokens": 12, "downsample": 4}
    assert "sampling" not in d  # the default (every residual layer) is not written
    assert CARDS[0].to_dict()["sampling"] == {"residual_layers": 0}
    head = CARDS[2].to_dict()
    assert head == {"kind": "human", "input_size": 128, "stride": 4.0, "keypoints": list(KEYPOINT_SETS["human"])}
    assert TextEncoderCard().to_dict() == {} and BlazePoseCard().to_dict() == {}
    # a value the card already holds keeps its form (4 stays 4, not 4.0)
    assert HeadCard.from_dict({"input_size": 64, "stride": 4, "keypoints": ["a"]}).to_dict()["stride"] == 4


@pytest.mark.parametrize("cls,card,field", [
    (BaseCard, {"config": {"num_codes": 5, "num_quantizers": 2, "max_tokens": 9}}, "config.downsample"),
    (BaseCard, {"config": {"num_quantizers": 2, "max_tokens": 9, "downsample": 4}}, "config.num_codes"),
    (BaseCard, {"name": "no config"}, "config.num_quantizers"),
    (HeadCard, {"stride": 4, "keypoints": ["a"]}, "input_size"),
    (HeadCard, {"input_size": 64, "keypoints": ["a"]}, "stride"),
    (HeadCard, {"input_size": 64, "stride": 4}, "keypoints"),
])
def test_a_card_lacking_a_required_field_names_it(cls, card, field, tmp_path):
    with pytest.raises(CardError, match=f"lacks the required field '{field}'") as e:
        cls.from_dict(card)
    assert isinstance(e.value, AnyActError) and isinstance(e.value, KeyError)
    path = tmp_path / "card.json"
    path.write_text(json.dumps(card))
    with pytest.raises(CardError, match=f"{path}.*{cls.__name__}.*'{field}'"):
        cls.load(path)


@pytest.mark.parametrize("card,field,what", [
    ({"input_size": "64", "stride": 4, "keypoints": ["a"]}, "input_size", "an integer"),
    ({"input_size": 64.5, "stride": 4, "keypoints": ["a"]}, "input_size", "an integer"),
    ({"input_size": 64, "stride": None, "keypoints": ["a"]}, "stride", "a number"),
    ({"input_size": 64, "stride": 4, "keypoints": "nose"}, "keypoints", "a list of names"),
])
def test_a_card_field_of_the_wrong_type_names_it(card, field, what):
    with pytest.raises(CardError, match=f"'{field}' must be {what}"):
        HeadCard.from_dict(card)


def test_a_card_the_runtime_could_not_read_fails_at_export_time(tmp_path):
    # write_card types a card by its file name: base.json must be a BaseCard, condition.json is free
    with pytest.raises(CardError, match="'config.max_tokens'"):
        write_card(tmp_path / "base.json", {"config": {"num_codes": 5, "num_quantizers": 2, "downsample": 4}})
    with pytest.raises(CardError, match="human.json.*'keypoints'"):
        write_card(tmp_path / "human.json", {"input_size": 64, "stride": 4})
    assert not list(tmp_path.iterdir())  # nothing was written
    assert write_card(tmp_path / "condition.json", {"graph": {"file": "g.onnx"}}) == {"graph": {"file": "g.onnx"}}
    assert read_card(tmp_path / "condition.json") == {"graph": {"file": "g.onnx"}}
    (tmp_path / "bad.json").write_text("[1, 2]")
    with pytest.raises(CardError, match="a model card is a JSON object"):
        read_card(tmp_path / "bad.json")


@pytest.mark.torch
def test_the_head_exporter_writes_through_the_card(tmp_path):
    pytest.importorskip("torch")
    from anyact_export.vfe import export_head, tiny_head
    names = list(KEYPOINT_SETS["human"])
    card = export_head(tiny_head(), tmp_path / "human.onnx", {"kind": "human", "keypoints": names})
    loaded = HeadCard.load(tmp_path / "human.json")
    assert loaded == HeadCard(input_size=64, stride=4.0, keypoints=tuple(names))
    assert loaded.raw == json.loads(json.dumps(card)) and loaded.raw["graph"]["file"] == "human.onnx"
    with pytest.raises(CardError, match="'keypoints'"):  # at export time, not when the head is loaded
        export_head(tiny_head(), tmp_path / "other" / "human.onnx", {"kind": "human"})
    assert not (tmp_path / "other" / "human.json").exists()


@pytest.mark.parametrize("path", _shipped(), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_shipped_card_loads_into_its_typed_class(path):
    cls = card_type(path)
    raw = read_card(path)
    if path.name == "condition.json":  # the runtime reads nothing from it: no typed class
        assert cls is None and "sha256" in raw["graph"]
        return
    assert cls is not None, f"{path}: no typed class in anyact_runtime.cards.CARD_TYPES"
    card = cls.load(path)
    assert card.raw == raw and type(card).from_dict(card.to_dict()) == card
    assert json.dumps(card.to_dict()) == json.dumps(raw)  # merging the typed fields back changes nothing


def test_every_card_type_has_a_shipped_card():
    names = {p.name for p in _shipped()}
    assert set(CARD_TYPES) <= names and names - set(CARD_TYPES) == {"condition.json"}
