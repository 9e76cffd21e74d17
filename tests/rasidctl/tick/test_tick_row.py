"""The tick row is declared once (rasidctl/tick/row.py) and everything that writes or reads one follows it."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from rasidctl.runtime import channels
from rasidctl.runtime.telemetry import csv_fields
from rasidctl.tick.row import BY_NAME, COLUMNS, HEADER, INTEGER, NUMBER, PHASE, TIME, TickRow, markdown_table

ROOT = Path(__file__).resolve().parents[3]


def _example() -> TickRow:
    values = {TIME: 1.0005, INTEGER: 7, PHASE: 1, NUMBER: 0.25}
    return TickRow(**{c.name: values[c.kind] + (i if c.kind == NUMBER else 0) for i, c in enumerate(COLUMNS)})


def test_the_row_the_header_and_the_schema_are_the_one_table_in_its_order():
    assert TickRow._fields == HEADER == tuple(c.name for c in COLUMNS)
    assert len(set(HEADER)) == len(HEADER) and set(BY_NAME) == set(HEADER)
    schema = channels.SCHEMAS[channels.TICK][1]["properties"]
    assert list(schema)[:len(HEADER)] == list(HEADER)  # the message's members in the row's order
    for column in COLUMNS:
        member = schema[column.name]
        assert member["description"] == column.description
        assert member["type"] == {INTEGER: "integer", PHASE: "string"}.get(column.kind, ["number", "null"])
    assert set(schema) == set(HEADER) | {c.name for c in channels.DERIVED} | {"job"}


def test_the_tick_message_carries_every_column_by_name_and_its_kind():
    row = _example()
    message = channels.tick_message(row, 100.0)
    for column in COLUMNS:
        value = getattr(row, column.name)
        if column.kind == PHASE:
            assert message[column.name] == channels.PHASE_NAMES[value]
        else:
            assert message[column.name] == value, column.name
    assert message["tip_error_mm"] == (row.x2 - row.x_d) * 1e3 and message["force_limit"] == 100.0
    assert json.loads(channels.encode_tick(row, 100.0)) == message


def test_a_nan_column_is_null_in_json_and_nan_in_the_csv():
    row = _example()._replace(encoder=math.nan)
    assert channels.tick_message(row)["encoder"] is None
    assert json.loads(channels.encode_tick(row))["encoder"] is None
    text = io.StringIO()
    csv.writer(text).writerow(csv_fields(row))
    parsed = dict(zip(HEADER, next(csv.reader(io.StringIO(text.getvalue())))))
    assert parsed["encoder"] == "nan" and parsed["t"] == "1.000500" and parsed["tick"] == "7"
    assert float(parsed["x_d"]) == row.x_d  # round trip


def test_docs_recording_shows_the_columns_as_declared():
    assert markdown_table() in (ROOT / "docs" / "recording.md").read_text(encoding="utf-8")
