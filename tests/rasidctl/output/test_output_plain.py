"""Results as strict JSON: numpy values as builtins, never a string in a number's place, no NaN."""

from __future__ import annotations

import io
import json

import numpy as np

from rasidctl.output.plain import plain, print_json, strict_json


def test_strict_json_writes_numpy_integers_and_floats_as_numbers_not_strings():
    value = {"ticks": np.int64(2571), "mse": np.float64(1.5e-7), "flags": np.array([1, 2], dtype=np.uint8),
             "ok": np.bool_(True)}
    for compact in (True, False):
        back = json.loads(strict_json(value, compact=compact))
        assert back == {"ticks": 2571, "mse": 1.5e-7, "flags": [1, 2], "ok": True}
        assert type(back["ticks"]) is int and type(back["ok"]) is bool


def test_strict_json_writes_a_non_finite_float_as_null_anywhere_in_the_value():
    value = {"a": [1.0, float("nan")], "b": {"c": np.float64("inf")}, "d": (-np.inf,)}
    text = strict_json(value)
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": [1.0, None], "b": {"c": None}, "d": [None]}


def test_print_json_prints_one_line_that_parses_back_to_the_plain_value():
    value = {"x": np.arange(3.0), "z": complex(1, -2), "name": "run"}
    out = io.StringIO()
    print_json(value, out)
    text = out.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert json.loads(text) == plain(value) == {"x": [0.0, 1.0, 2.0], "z": [1.0, -2.0], "name": "run"}
    assert text == strict_json(value, compact=False) + "\n" and ", " in text  # the readable form
