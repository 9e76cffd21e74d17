"""The schema engine: layers merged key by key, validated once, one-line errors naming the layer.

And the point of it: ``rasidctl`` and the emulator declare their schemas with
it, so the same document means the same to both programs.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest

import yamlconf
from yamlconf import Layers, leaf, located, mapping_of, section
from yamlconf.values import Invalid, choice, integer, number, optional, path_text, vector


@dataclass(frozen=True)
class Motor:
    kp: float = leaf(number(gt=0.0, le=1e9, unit="N/m"), "gain")
    mode: str = leaf(choice("a", "b"), "mode")
    limit: float | None = leaf(optional(number(ge=0.0)), "limit", None)

    def _check(self, fail):
        if self.mode == "b" and self.limit is None:
            fail("limit", "expected a limit because mode is 'b'")


def _tag(value, where):
    if value != "ok":
        raise ValueError(f"{where}: not ok")
    return value


@dataclass(frozen=True)
class Root:
    seed: int = leaf(integer(ge=0, le=10), "seed")
    tag: str = located(_tag, "a value with its own language")
    motor: Motor = section(Motor, "the motor")
    presets: dict = mapping_of(Motor, "named motors")

    def _check(self, fail):
        if self.seed > 5 and self.motor.kp < 1.0:
            fail("motor.kp", "expected kp >= 1 when seed > 5")


BASE = {"seed": 1, "tag": "ok", "motor": {"kp": 10.0, "mode": "a"}}


def _build(*layers):
    built = Layers(BASE, "defaults")
    for source, layer in layers:
        built.apply(layer, source)
    return built.build(Root)


def test_layers_override_key_by_key_and_keep_the_rest():
    root = _build(("f.yaml", {"motor": {"kp": 20.0}}), ("--mode", {"motor": {"mode": "b", "limit": 3}}))
    assert (root.seed, root.motor.kp, root.motor.mode, root.motor.limit) == (1, 20.0, "b", 3.0)
    assert root.presets == {}


def test_an_empty_section_in_a_layer_changes_nothing():
    assert _build(("f.yaml", {"motor": None})).motor == _build().motor


@pytest.mark.parametrize("layer, message", [
    ({"motor": {"kp": -1}}, "f.yaml: motor.kp: expected a number > 0 [N/m], got -1"),
    ({"motor": {"kpp": 1}}, "f.yaml: motor.kpp: unknown key; did you mean 'kp'?"),
    ({"zzz": 1}, "f.yaml: zzz: unknown key; known keys: seed, tag, motor, presets"),
    ({"motor": 5}, "f.yaml: motor: expected a mapping (section), got 5"),
    ({"seed": True}, "f.yaml: seed: expected a whole number >= 0 and <= 10, got True"),
    ({"motor": {"mode": "b"}}, "f.yaml: motor.limit: expected a limit because mode is 'b'"),
    ({"presets": {"x": {"kp": 1}}}, "f.yaml: presets.x.mode: missing required key"),
    ({"presets": [1]}, "f.yaml: presets: expected a mapping of names, got [1]"),
])
def test_every_problem_is_one_line_naming_the_layer_and_the_key(layer, message):
    with pytest.raises(yamlconf.DocumentError) as info:
        _build(("f.yaml", layer))
    assert str(info.value) == message


def test_a_cross_section_rule_blames_the_layer_that_set_the_key():
    with pytest.raises(yamlconf.DocumentError) as info:
        _build(("f.yaml", {"seed": 9}), ("--kp", {"motor": {"kp": 0.5}}))
    assert str(info.value) == "--kp: motor.kp: expected kp >= 1 when seed > 5"


def test_a_located_parser_is_told_where_its_value_came_from():
    with pytest.raises(ValueError, match="^f.yaml: tag: not ok$"):
        _build(("f.yaml", {"tag": "bad"}))


def test_a_key_missing_from_the_base_is_named():
    with pytest.raises(yamlconf.DocumentError, match="^defaults: motor.mode: missing required key$"):
        Layers({"seed": 1, "tag": "ok", "motor": {"kp": 1.0}}, "defaults").build(Root)


@pytest.mark.parametrize("parser, value, expected", [
    (vector(2, number(), "numbers"), [1, "x"], "element 1: expected a number"),
    (path_text, "a\x00b", "a non-empty path"),
    (path_text, "x" * 300, "a non-empty path"),
    (number(), float("inf"), "a finite number"),
])
def test_value_parsers_say_what_they_expected(parser, value, expected):
    with pytest.raises(Invalid, match=expected):
        parser(value)


# --- both programs, one engine ---------------------------------------------

def _rasidctl(path):
    from rasidctl.config import load_config
    from rasidctl.errors import ConfigError

    try:
        return load_config(path), None
    except ConfigError as exc:
        return None, str(exc)


def _sim_device(path):
    from sim_device.config import load_config
    from sim_device.errors import ConfigError

    try:
        return load_config(path), None
    except ConfigError as exc:
        return None, str(exc)


@pytest.mark.parametrize("text, problem", [
    ("plant:\n  m1: -8\n", "plant.m1: expected a number > 0 [kg], got -8"),
    ("plant:\n  m1: 1.0e300\n", "plant.m1: expected a number <= 10000 [kg], got 1e+300"),
    ("plant:\n  m22: 1\n", "plant.m22: unknown key; did you mean 'm2'?"),
    ("plant:\n  k: '3e4'\n", "plant.k: expected a number > 0 and <= 1e+09 [N m/rad], got '3e4'"),
    ("plant: 5\n", "plant: expected a mapping (section), got 5"),
    ("plant:\n  m1: 8\n  m1: 9\n", "invalid YAML: line 3, column 3: duplicate key 'm1'"),
])
def test_the_same_mistake_gets_the_same_message_from_both_programs(tmp_path, text, problem):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    (_, ours), (_, emulator) = _rasidctl(path), _sim_device(path)
    assert ours == emulator == f"{path}: {problem}"


def test_both_programs_take_the_same_valid_document_the_same_way(tmp_path):
    # the two disagreements: 1.5e5 (a YAML 1.2 float) and an empty section
    path = tmp_path / "c.yaml"
    path.write_text("plant:\n  m2: 2.95e0\n  k: 3.0e4\n")
    (ours, _), (emulator, _) = _rasidctl(path), _sim_device(path)
    assert (ours.plant.m2, ours.plant.k) == (emulator.plant.params.m2, emulator.plant.params.k) == (2.95, 30000.0)
    path.write_text("plant:\n  # m2: 3.0\n")
    (ours, _), (emulator, _) = _rasidctl(path), _sim_device(path)
    assert ours.plant.m2 == emulator.plant.params.m2 == 2.55
