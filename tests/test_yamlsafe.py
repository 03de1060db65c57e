"""udetask.yamlsafe's writing side: dump_text (libyaml's emitter where PyYAML has it) writes
what PyYAML's pure-Python SafeDumper writes for every shipped config and awkward data, and
where libyaml folds a long quoted string elsewhere the text still reads back the same."""

from __future__ import annotations

import pytest
import yaml
from conftest import CONFIGS

from udetask.loading import load_config
from udetask.yamlsafe import YAMLInputError, dump_text, load_text


def _reference(data):
    return yaml.safe_dump(data, sort_keys=False)


def test_every_shipped_config_is_written_as_the_safe_dumper_writes_it():
    for path in sorted(CONFIGS.glob("*.yaml")):
        data = load_config(path, []).dump()
        assert dump_text(data) == _reference(data), path.name


def test_awkward_values_are_written_alike_and_read_back():
    data = {"z": 1, "a": [1.5e-300, -0.0, float("inf"), None, True, "yes", "3", "",
                          "τ_d = 0.2 sin(t)", "x: y", "- item", "#", "'quoted'",
                          "line\nbreak", "a" * 200],
            "nested": {"b": {"c": [[1, 2], {"d": []}]}, "e": {}}, "ü": 2}
    text = dump_text(data)
    assert text == _reference(data)
    assert list(yaml.safe_load(text)) == ["z", "a", "nested", "ü"]     # keys in their order
    assert yaml.safe_load(text) == data


def test_a_long_quoted_string_reads_back_the_same_however_it_is_folded():
    data = {"robot": {"urdf": "../robots/" + "dossier é/" * 10, "tab": "a\tb " * 30},
            "": 1, "a\rb": 2}
    assert yaml.safe_load(dump_text(data)) == data == yaml.safe_load(_reference(data))


def test_a_number_with_an_exponent_and_no_point_is_a_number():
    # YAML 1.2 reads 5e-4 as a number, PyYAML (YAML 1.1) as text; a config's number fields
    # refuse text (udetask.strict_numbers), so the loader must read it as the number it is
    assert load_text("a: 5e-4\nb: -2E+5\nc: [1e3, 10e1]") == {"a": 5e-4, "b": -2e5,
                                                              "c": [1e3, 100.0]}
    # and with a point but an unsigned exponent (an outside review: 4.0e1 became text)
    assert load_text("a: [4.0e1, 1.5E3, .4e2, -2.e-3]") == {"a": [40.0, 1500.0, 40.0, -0.002]}
    # quoted, or not a number: text, as before
    assert load_text("a: '5e-4'\nb: 5e\nc: e5\nd: 0x1e3") == {"a": "5e-4", "b": "5e",
                                                             "c": "e5", "d": 0x1e3}


def test_scalars_are_read_by_yaml_1_2s_core_schema():
    """YAML 1.1's readings PyYAML would make (the tester's: a duration 1:00 ran 60 s, 010 was
    8) are text, which number fields refuse by name; 1.2's octal and hex are numbers."""
    assert load_text("a: [010, 0o10, 0x1F, 1:00, 1_0, 190:20:30, +5, -.inf]") == {
        "a": [10, 8, 31, "1:00", "1_0", "190:20:30", 5, float("-inf")]}
    assert load_text("a: [yes, no, on, off, y, true, FALSE, 2001-12-14]") == {
        "a": ["yes", "no", "on", "off", "y", True, False, "2001-12-14"]}
    nan = load_text("a: .nan")["a"]
    assert nan != nan


@pytest.mark.parametrize("text", ["a: !!set {x, z}", "a: !!binary aGVsbG8=",
                                  "a: !!timestamp 2001-12-14", "a: !!omap [{x: 1}]",
                                  "a: !!pairs [{x: 1}]"])
def test_tags_that_build_other_than_plain_data_are_refused(text):
    """!!set came out in another order in each process (PYTHONHASHSEED): task.axes: !!set
    {x, z} gave another run each time, both ok."""
    with pytest.raises(YAMLInputError, match=r"the tag !!\w+ at line 1 builds other than "
                                             "plain data"):
        load_text(text)


@pytest.mark.parametrize("text, tag", [("a: !mytag ude", "!mytag"),
                                       ("a: !!python/object/apply:os.system [ls]",
                                        "!!python/object/apply:os.system")])
def test_any_other_tag_is_refused_as_not_plain_data(text, tag):
    # (an outside tester: "YAML syntax error ... could not determine a constructor", no fix)
    with pytest.raises(YAMLInputError) as info:
        load_text(text)
    assert str(info.value).startswith(f"the tag {tag} at line 1 builds other than plain data")


def test_an_integer_of_thousands_of_digits_is_one_line():
    with pytest.raises(YAMLInputError, match="has more than 400 digits"):
        load_text("seed: 1" + "0" * 5000)


@pytest.mark.parametrize("text", ["1e3", "0o17", "+.5", "1.5e3", "010", "1:00", "yes", "true",
                                  ".inf", "0x1F", "2001-12-14", "~", "null", ""])
def test_text_that_reads_as_another_type_is_written_quoted(text):
    """config.yaml and best.yaml are read back: a string 1.1's rules wrote bare ('1e3') came
    back as a number under the 1.2 reading."""
    assert load_text(dump_text({"a": text, "b": [text]})) == {"a": text, "b": [text]}
