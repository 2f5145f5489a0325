"""The reader validates against `inlined_schema()` (the schema with its $defs references
replaced by their definitions, for speed): on documents broken in random places it gives
the same errors, at the same places, from the same keywords, as the schema as written."""
from __future__ import annotations

import copy
import json
import random
from pathlib import Path

import jsonschema

from shipcad.readers.native import inlined_schema, json_schema

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
JUNK = [None, -1, 0, 1.5, "x", [], {}, [1, 2], {"a": 1}, True, -1e9, [0, 0, 0], "steel"]


def _errors(validator, document):
    return sorted((list(map(str, e.absolute_path)), e.message, e.validator) for e in validator.iter_errors(document))


def _paths(node, path=()):
    yield path
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, path + (key,))
    elif isinstance(node, list):
        for k, value in enumerate(node[:3]):
            yield from _paths(value, path + (k,))


def test_the_inlined_schema_has_no_references_and_finds_what_the_schema_finds():
    assert '"$ref"' not in json.dumps(inlined_schema())
    written = jsonschema.Draft202012Validator(json_schema())
    inlined = jsonschema.Draft202012Validator(inlined_schema())
    base = json.loads((FIXTURES / "deck_panel.json").read_text())
    assert _errors(written, base) == _errors(inlined, base) == []
    rng = random.Random(3)
    places = list(_paths(base))[1:]
    broken = 0
    for _ in range(400):
        document = copy.deepcopy(base)
        path = rng.choice(places)
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        if isinstance(parent, dict) and rng.random() < 0.3:
            del parent[path[-1]]
        else:
            parent[path[-1]] = rng.choice(JUNK)
        plates = document.get("plates")
        if rng.random() < 0.3 and isinstance(plates, list) and plates and isinstance(plates[0], dict):
            plates[0]["unknown_field"] = 1
        want = _errors(written, document)
        broken += bool(want)
        assert _errors(inlined, document) == want
    assert broken > 200
