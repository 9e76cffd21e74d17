"""deploy/foxglove-layout.json: every signal it plots exists, typed, on the channels rasidctl writes and streams."""

from __future__ import annotations

import json

from unitfile import DEPLOY

from rasidctl.output.layout_figure import panel_paths
from rasidctl.runtime import channels

LAYOUT = DEPLOY / "foxglove-layout.json"


def test_every_plotted_path_is_a_numeric_field_of_a_channels_schema():
    layout = json.loads(LAYOUT.read_text())
    panels = panel_paths(layout)
    assert set(panels) == {"Plot!tip", "Plot!error", "Plot!force", "Plot!innovations", "Plot!link"}
    for panel, paths in panels.items():
        assert paths, panel
        for topic, field, _label in paths:
            properties = channels.SCHEMAS[topic][1]["properties"]
            assert field in properties, (panel, topic, field)
            kinds = properties[field]["type"]
            assert {"number", "integer"} & set(kinds if isinstance(kinds, list) else [kinds]), (topic, field)


def test_the_log_panel_shows_the_events_channel_and_every_panel_is_placed():
    layout = json.loads(LAYOUT.read_text())
    assert layout["configById"]["RosOut!events"]["topicToRender"] == channels.EVENTS
    assert channels.SCHEMAS[channels.EVENTS][0] == "foxglove.Log"

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(layout["configById"])


def test_the_live_stream_carries_what_the_tick_and_event_panels_need():
    layout = json.loads(LAYOUT.read_text())
    live = [(t, f) for paths in panel_paths(layout).values() for t, f, _ in paths if t in channels.LIVE_TOPICS]
    assert {f for _t, f in live} >= {"x_d", "x2", "tip_error_mm", "force", "cmd_force", "force_limit",
                                    "nis_encoder", "nis_accel", "nis_camera", "reply_latency_us"}
