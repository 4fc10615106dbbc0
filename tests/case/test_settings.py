from pathlib import Path

import pytest

from ergosearch import docs
from ergosearch.case.settings import SCHEMA, apply_overrides, load, validate
from ergosearch.case.templates import TEMPLATES, template_settings
from ergosearch.domain.terms import SettingsError


@pytest.mark.parametrize("name", TEMPLATES)
def test_templates_are_valid_and_explicit(name):
    raw = template_settings(name)
    s = validate(raw, name)
    assert s["name"] == name
    # every top-level section is written out in the template (nothing left to hidden defaults)
    assert set(raw) == set(SCHEMA)


def test_defaults_fill_missing_keys():
    s = validate({"agents": {"count": 4}})
    assert s["agents"]["count"] == 4 and s["agents"]["speed"] == 0.015
    assert s["control"]["dt"] == 0.2 and s["transport"]["substeps"] is None and s["transport"]["scheme"] == "auto"


@pytest.mark.parametrize("data, message", [
    ({"agents": {"cout": 3}}, r"f\.yaml: unknown key agents\.cout \(allowed here: count, speed"),
    ({"agent": {}}, r"f\.yaml: unknown key agent \(allowed here: name, domain"),
    ({"agents": {"count": "three"}}, r"f\.yaml: agents\.count: must be an integer >= 1 and <= 1000, got 'three'"),
    ({"agents": {"count": 0}}, r"agents\.count: must be an integer >= 1"),
    ({"agents": {"count": 2.0}}, r"agents\.count: must be an integer"),
    ({"control": {"dt": -0.2}}, r"control\.dt: must be a number > 0, got -0\.2"),
    ({"control": {"dt": float("nan")}}, r"control\.dt: must be a number > 0"),
    ({"control": {"method": "fast"}}, r"control\.method: must be one of dynamic, static, got 'fast'"),
    ({"agents": {"sensor": {"mu": 1.5}}}, r"agents\.sensor\.mu: must be a number > 0 and <= 1, got 1\.5"),
    ({"agents": {"sensor": "camera"}}, r"agents\.sensor: must be a mapping of keys"),
    ({"domain": {"size": [1.0]}}, r"domain\.size: must be a pair \[x, y\] of numbers"),
    ({"domain": {"kind": "geojson", "bbox": [14.3, 44.6, 14.2, 44.7]}}, r"domain\.bbox: must be \[lon_min"),
    ({"targets": {"areas": [{"kind": "gaussian", "centre": [0.5, 0.5]}]}}, r"targets\.areas\.0: a gaussian area needs"),
    ({"targets": {"areas": [{"kind": "uniform", "polygon": [[0, 0], [1, 0]]}]}},
     r"targets\.areas\.0\.polygon: must be a list of at least 3"),
    ({"transport": {"drift_error": {"e": 330}}}, r"transport\.drift_error: must be \{e"),
    ({"agents": {"count": 2, "start": [[0.1, 0.1, 0.0]]}}, r"agents\.start: must be null or 2 triples"),
    ({"control": {"duration": 0.1}}, r"control\.duration: must be >= control\.dt"),
    ({"mission": {"flights": 6}}, r"mission\.endurance: must be > 0 s when mission\.flights > 1"),
])
def test_bad_values_name_file_key_and_what_is_allowed(data, message):
    with pytest.raises(SettingsError, match=message):
        validate(data, "f.yaml")


def test_load_reports_yaml_syntax_errors_with_the_line(tmp_path):
    p = tmp_path / "search.yaml"
    p.write_text("agents:\n  count: 3\n  speed: [1, 2\n")
    with pytest.raises(SettingsError, match=r"search\.yaml: not valid YAML at line \d"):
        load(p)
    with pytest.raises(SettingsError, match=r"missing\.yaml: file is missing"):
        load(tmp_path / "missing.yaml")


def test_overrides_are_dotted_and_typed():
    raw = template_settings("cavity")
    out = apply_overrides(raw, ["agents.count=4", "mesh.fvm_cell_size=0.01", "control.method=static",
                                "targets.areas.0.weight=3", "agents.start=null"])
    s = validate(out)
    assert s["agents"]["count"] == 4 and s["mesh"]["fvm_cell_size"] == 0.01
    assert s["control"]["method"] == "static" and s["targets"]["areas"][0]["weight"] == 3.0
    assert raw["agents"]["count"] == 3, "the template mapping is not changed"


@pytest.mark.parametrize("item, message", [
    ("agents.cout=4", r"--set agents\.cout: unknown key 'cout' \(allowed here: count"),
    ("agents", r"expected key=value"),
    ("agents=3", r"--set agents: is a section"),
    ("targets.areas.9.weight=1", r"targets\.areas has 5 entries"),
])
def test_bad_overrides(item, message):
    with pytest.raises(SettingsError, match=message):
        apply_overrides(template_settings("cavity"), [item])


def test_case_format_doc_lists_every_key():
    path = Path(__file__).resolve().parents[2] / "docs" / "case-format.md"
    text = path.read_text()
    assert docs.render(text) == text, "docs/case-format.md is stale: run `make docs`"

    def walk(schema, prefix=""):
        for k, v in schema.items():
            if isinstance(v, dict):
                yield from walk(v, f"{prefix}{k}.")
            elif hasattr(v, "schema"):
                yield f"{prefix}{k}"
                yield from walk(v.schema, f"{prefix}{k}[i].")
            else:
                yield f"{prefix}{k}"

    for key in walk(SCHEMA):
        assert f"`{key}`" in text, key
