"""The one strict JSON parser (anyact_runtime.strict_json): each rule refuses with its kind and a
message naming what is wrong; valid documents parse exactly as json.loads does."""
import json

import pytest

from anyact_runtime import strict_json as SJ

BAD = {
    "nan": ('{"a": NaN}', "constant", "NaN is not allowed"),
    "infinity": ('[1, -Infinity]', "constant", "-Infinity is not allowed"),
    "duplicate": ('{"a": 1, "b": {"c": 1, "c": 2}}', "duplicate", "duplicate key 'c'"),
    "syntax": ('{"a": 1,}', "syntax", "not valid JSON: Expecting property name"),
    "empty": ("  \n", "empty", "empty"),
    "encoding": (b'{"a": "\xff"}', "encoding", "not UTF-8 text (invalid byte at position 7)"),
    "depth": ("[" * 33 + "]" * 33, "depth", "33 levels; at most 32"),
    "digits": ('{"n": ' + "9" * 5000 + "}", "digits", "too many digits"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_each_rule_refuses_with_its_kind(case):
    raw, kind, msg = BAD[case]
    with pytest.raises(SJ.StrictJSONError, match=msg.replace("(", r"\(").replace(")", r"\)")) as e:
        SJ.loads(raw)
    assert e.value.kind == kind and isinstance(e.value, ValueError)


def test_valid_documents_parse_like_json_loads():
    docs = ['{"frame": 0, "points": {"root": [1.5, 2]}}', "[]", '"x"', "3", '{"a": [1, {"b": null}]}',
            "[" * 32 + "]" * 32, '{"s": "[{not nesting}]"}']
    for d in docs:
        assert SJ.loads(d) == json.loads(d)
    assert SJ.loads('\ufeff{"a": 1}'.encode()) == {"a": 1}  # a UTF-8 BOM is allowed
    assert SJ.nesting_depth('{"a": "[[[", "b": [[1]]}') == 3  # brackets inside strings do not count
