"""Draw a Foxglove layout's panels from an MCAP recording: the project's own view of the same channels.

Where no Foxglove or PlotJuggler can run (a headless machine, CI), this
draws what ``deploy/foxglove-layout.json`` shows in Foxglove: each ``Plot!``
panel's message paths (``/topic.field``) against the messages' log time, and
the ``RosOut!`` (Log) panel's events as text. It reads the file with the
``mcap`` library's own reader, not rasidctl's, so it also shows that any
MCAP reader finds named, typed signals in it.
"""

from __future__ import annotations

import json
from pathlib import Path


def panel_paths(layout: dict) -> dict[str, list[tuple[str, str, str]]]:
    """``{panel id: [(topic, field, label)]}`` of the layout's Plot panels."""
    out = {}
    for panel, config in layout["configById"].items():
        if panel.startswith("Plot!"):
            out[panel] = []
            for path in config["paths"]:
                topic, _, field = path["value"].rpartition(".")
                out[panel].append((topic, field, path.get("label", path["value"])))
    return out


def series(recording: str | Path, layout: dict) -> tuple[dict, list]:
    """The layout's signals from the recording: ``({(topic, field): (times_s, values)}, events)``,
    times in seconds from the file's first message."""
    from mcap.reader import make_reader

    wanted = {(topic, field) for paths in panel_paths(layout).values() for topic, field, _ in paths}
    topics = {topic for topic, _ in wanted}
    log_topics = {c.get("topicToRender") for p, c in layout["configById"].items() if p.startswith("RosOut!")}
    data = {key: ([], []) for key in wanted}
    events = []
    with open(recording, "rb") as handle:
        reader = make_reader(handle)
        start = reader.get_summary().statistics.message_start_time
        for _schema, channel, message in reader.iter_messages(topics=sorted(topics | log_topics),
                                                             log_time_order=True):
            value = json.loads(message.data)
            t = (message.log_time - start) * 1e-9
            if channel.topic in log_topics:
                events.append((t, value.get("level", 0), value.get("message", "")))
            for topic, field in wanted:
                if topic == channel.topic and value.get(field) is not None:
                    data[(topic, field)][0].append(t)
                    data[(topic, field)][1].append(value[field])
    return data, events


def render(layout_path: str | Path, recording: str | Path, output: str | Path, title: str | None = None) -> dict:
    """Draw the layout's panels from the recording into ``output`` (PNG); returns the
    number of points drawn per ``/topic.field``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layout = json.loads(Path(layout_path).read_text())
    panels = panel_paths(layout)
    data, events = series(recording, layout)
    figure, axes = plt.subplots(len(panels) + 1, 1, figsize=(11, 2.4 * (len(panels) + 1)))
    for axis in axes[1:-1]:  # the plots share the time axis (the log below is text)
        axis.sharex(axes[0])
    counts = {}
    for axis, (panel, paths) in zip(axes, panels.items()):
        for topic, field, label in paths:
            times, values = data[(topic, field)]
            counts[f"{topic}.{field}"] = len(values)
            if values:
                axis.plot(times, values, label=label, linewidth=0.9,
                          marker="." if len(values) < 200 else None, markersize=3)
        axis.set_title(layout["configById"][panel].get("title", panel), fontsize=9, loc="left")
        axis.legend(fontsize=7, loc="upper right")
        axis.grid(alpha=0.3)
        if axis is not axes[-2]:
            axis.tick_params(labelbottom=False)
    log_axis = axes[-1]
    log_axis.axis("off")
    log_axis.set_title("/rasidctl/events (Log panel)", fontsize=9, loc="left")
    shown = events[-12:]
    for i, (t, level, text) in enumerate(shown):
        log_axis.text(0.0, 1.0 - (i + 1) / (len(shown) + 1), f"{t:8.3f} s  [{level}]  {text}", fontsize=7,
                      family="monospace", transform=log_axis.transAxes, color="firebrick" if level >= 4 else "black")
    axes[-2].set_xlabel("log time [s] from the first message")
    figure.suptitle(title or f"{Path(recording).name} through {Path(layout_path).name}", fontsize=10)
    figure.tight_layout()
    figure.savefig(output, dpi=90)
    plt.close(figure)
    return counts
