"""MCAP recordings: every tick read back by the mcap library's own reader, the same table as the
CSV of the same run, replay and identify from the file, failures that never stop the run, and
hostile files refused in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import zstandard
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import Chunk, Header

from rasidctl.errors import RecordingError
from rasidctl.runtime import channels, mcap_recorder, telemetry
from rasidctl.tick.row import COLUMNS, HEADER, INTEGER, NUMBER, PHASE, TIME, TRUTH_COLUMNS, TickRow
from rasidctl.runtime.records import FrameLogError, Read, StopRequested
from rasidctl.runtime.mcap_read import McapFrameLog, read_mcap_table, summary_of
from rasidctl.runtime.mcap_recorder import McapRecorder
from rasidctl.runtime.recorders import open_frame_log, read_recording

MCAP_MAGIC = b"\x89MCAP0\r\n"


def rasidctl(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "rasidctl", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same lockstep run (deterministic) recorded as MCAP and as CSV, with their summaries."""
    folder = tmp_path_factory.mktemp("mcap")
    out = {}
    for name in ("run.mcap", "run.csv"):
        proc = rasidctl("run", "--json", "--trajectory", "55mm", "--clock", "lockstep", "--record", folder / name)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out[name] = (folder / name, json.loads(proc.stdout))
    return out


def test_every_tick_reads_back_with_the_mcap_librarys_own_reader_on_typed_channels(runs):
    path, summary = runs["run.mcap"]
    with path.open("rb") as handle:
        reader = make_reader(handle)
        info = reader.get_summary()
        topics = {channel.topic: info.schemas[channel.schema_id] for channel in info.channels.values()}
        assert {topic: schema.name for topic, schema in topics.items()} == {
            topic: name for topic, (name, _) in channels.SCHEMAS.items()}
        assert all(schema.encoding == "jsonschema" for schema in topics.values())
        assert all(channel.message_encoding == "json" for channel in info.channels.values())
        ticks = []
        properties = channels.SCHEMAS[channels.TICK][1]["properties"]
        for _schema, _channel, message in reader.iter_messages(topics=[channels.TICK]):
            tick = json.loads(message.data)
            assert set(tick) == set(channels.TICK_FIELDS)
            for name, value in tick.items():  # every value of the type its schema declares
                kinds = properties[name]["type"] if "type" in properties[name] else "string"
                kinds = kinds if isinstance(kinds, list) else [kinds]
                assert value is None and "null" in kinds or isinstance(value, {
                    "number": (int, float), "integer": int, "string": str}[kinds[0]]), (name, value)
            ticks.append(tick["tick"])
    assert len(ticks) == summary["ticks"] == summary["telemetry"]["rows"]
    assert np.all(np.diff(ticks) == 1)  # every tick, in order, none twice
    assert summary["telemetry"]["lost_rows"] == 0 and summary["telemetry"]["frame_log"]["lost_records"] == 0


def test_the_files_table_is_the_csvs_of_the_same_run_to_the_bit(runs):
    mcap_table, csv_table = read_recording(runs["run.mcap"][0]), read_recording(runs["run.csv"][0])
    assert set(mcap_table) == set(csv_table) == set(HEADER) | set(TRUTH_COLUMNS)
    differ = [c for c in csv_table if not np.array_equal(mcap_table[c], csv_table[c], equal_nan=True)]
    assert differ == ["reply_latency_us"]  # the wall clock: the one column two runs do not share
    assert np.isfinite(mcap_table["true_x2"]).all()


def test_the_events_say_the_drive_the_start_and_each_phase_and_the_metadata_hold_the_summary(runs):
    path, summary = runs["run.mcap"]
    with path.open("rb") as handle:
        reader = make_reader(handle)
        events = [json.loads(m.data) for _s, _c, m in reader.iter_messages(topics=[channels.EVENTS])]
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    kinds = [event["kind"] for event in events]
    assert kinds[:2] == ["drive", "enabled"] and kinds[-1] == "end"
    assert [e["message"] for e in events if e["kind"] == "phase"] == ["phase settle", "phase run", "phase hold"]
    assert events[-1]["message"] == "run ended: trajectory complete (exit 0)"
    assert json.loads(metadata["rasidctl.frame_log"]["meta"])["controller"] == "vsc"
    kept = summary_of(path)
    assert kept["tip_mse_mm2"] == summary["tip_mse_mm2"] and kept["exit_reason"] == "trajectory complete"


def test_replay_and_plot_read_the_mcap_as_they_read_the_csv(runs, tmp_path):
    upper = tmp_path / "RUN.MCAP"  # the extension in any case, as the recorder takes it
    os.link(runs["run.mcap"][0], upper)
    replayed = rasidctl("replay", "--json", upper)
    assert replayed.returncode == 0, replayed.stderr[-2000:]
    result = json.loads(replayed.stdout)
    assert result["setpoints_differing"] == 0 and result["setpoints_compared"] == runs["run.mcap"][1]["ticks"]
    lines = []
    for name in ("run.mcap", "run.csv"):
        plotted = rasidctl("plot", runs[name][0], "-o", tmp_path / f"{name}.png")
        assert plotted.returncode == 0, plotted.stderr[-2000:]
        lines.append(plotted.stdout.split(":", 1)[1])
    assert lines[0] == lines[1]  # the same scores, from the same numbers


def test_identify_reads_the_same_experiment_from_the_mcap_as_from_the_frame_log(runs):
    from rasidctl.identify.data import read_experiment

    a, b = read_experiment(runs["run.mcap"][0]), read_experiment(runs["run.csv"][0])
    for name in ("encoder", "accel", "force", "force_mean", "target", "camera_index", "camera_tip"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.first_tick == b.first_tick and a.drive == b.drive


@pytest.mark.parametrize("fraction", [0.3, 0.75, 0.999])
def test_a_file_cut_short_reads_to_its_last_whole_chunk_and_says_truncated(runs, tmp_path, fraction):
    data = runs["run.mcap"][0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * fraction)])
    with McapFrameLog(cut) as log:
        records = sum(1 for _ in log.records())
        assert log.truncated
    with open_frame_log(runs["run.mcap"][0]) as whole:
        total = sum(1 for _ in whole.records())
    assert 0 < records <= total and (records < total or fraction > 0.9)  # 0.999: inside the summary section
    table = read_mcap_table(cut)
    assert 0 < len(table["tick"]) <= runs["run.mcap"][1]["ticks"]
    if fraction == 0.75:  # and the command replays it, saying so (once: a process start is 2 s)
        replayed = rasidctl("replay", "--json", cut)
        assert replayed.returncode == 0 and json.loads(replayed.stdout)["truncated"], replayed.stderr[-2000:]


# --------------------------------------------------------------- the writer


def row(k):
    return TickRow(k / 1000, k, 1, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 1.5, float("nan"), 3, 1, k + 6, 0.0, 2.0,
            1e-6, 6, 50.0, 0.5, 1.0, 2.0)


def test_rows_and_records_reach_the_file_within_the_flush_interval_before_close(tmp_path):
    path = tmp_path / "live.mcap"
    recorder = McapRecorder(path, meta={"format": 1})
    for k in range(50):
        recorder.put(row(k))
    recorder.put_frames(StopRequested("SIGTERM"))
    deadline = __import__("time").monotonic() + 10 * telemetry.FLUSH_INTERVAL + 5.0
    while __import__("time").monotonic() < deadline and recorder.rows < 50:
        __import__("time").sleep(0.01)
    assert len(read_mcap_table(path)["tick"]) == 50  # on disk without close: a SIGKILL keeps them
    recorder.close()
    assert recorder.report()["rows"] == 50 and recorder.report()["frame_log"]["records"] == 1
    assert np.isnan(read_mcap_table(path)["encoder"]).all()  # NaN went out as null and came back


def test_a_failing_disk_ends_the_writing_never_the_run_and_counts_what_was_lost(tmp_path):
    full = os.open("/dev/full", os.O_WRONLY)
    recorder = McapRecorder(tmp_path / "full.mcap", fd=full, meta={"format": 1})
    for k in range(3000):
        recorder.put(row(k))  # never raises
        recorder.put_frames(StopRequested("SIGTERM"))
    recorder.finish(None, None, {"exit_code": 0})  # never raises either
    report = recorder.report()
    assert "space" in report["error"] and "space" in report["frame_log"]["error"]
    assert report["rows"] == 0 and report["lost_rows"] == 3000 and report["frame_log"]["lost_records"] == 3000


def test_a_writer_that_falls_behind_drops_rows_within_the_backlog_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(telemetry, "MAX_BACKLOG", 100)
    recorder = McapRecorder(tmp_path / "slow.mcap", meta={"format": 1})
    recorder.taken = -100  # as if the writer were 100 rows behind: the next puts find the bound reached
    for k in range(500):
        recorder.put(row(k))
    assert recorder.dropped == 500 and recorder.queued == 0
    recorder.close()
    assert recorder.report()["dropped_backlog"] == 500


def test_events_are_bounded_per_run(tmp_path):
    recorder = McapRecorder(tmp_path / "events.mcap", meta={"format": 1})
    for _ in range(mcap_recorder.MAX_EVENTS + 50):
        recorder.put_event("stopping", channels.INFO, "again")
    recorder.close()
    with (tmp_path / "events.mcap").open("rb") as handle:
        kept = sum(1 for _ in make_reader(handle).iter_messages(topics=[channels.EVENTS]))
    assert kept == mcap_recorder.MAX_EVENTS + 1  # and the recording's end


def test_an_existing_file_is_never_overwritten(tmp_path):
    path = tmp_path / "old.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="exists"):
        McapRecorder(path, meta={"format": 1})
    assert path.read_bytes() == b"precious"


# -------------------------------------------------------------- hostile files


def crafted(chunk: Chunk) -> bytes:
    builder = RecordBuilder()
    Header(profile="", library="test").write(builder)
    chunk.write(builder)
    return MCAP_MAGIC + builder.end()


@pytest.mark.parametrize("chunk, words", [
    (Chunk(compression="zstd", data=zstandard.compress(b"\0" * 100), message_start_time=0, message_end_time=0,
           uncompressed_crc=0, uncompressed_size=100 << 20), "uncompressed"),
    (Chunk(compression="zstd", data=zstandard.compress(b"\0" * 5000), message_start_time=0, message_end_time=0,
           uncompressed_crc=0, uncompressed_size=100), "declares another size"),
    (Chunk(compression="lz4", data=b"\0" * 10, message_start_time=0, message_end_time=0, uncompressed_crc=0,
           uncompressed_size=10), "'lz4'"),
    (Chunk(compression="zstd", data=b"not zstd at all", message_start_time=0, message_end_time=0,
           uncompressed_crc=0, uncompressed_size=15), "not zstd"),
])
def test_a_chunk_beyond_the_bounds_is_refused_before_it_is_decompressed(tmp_path, chunk, words):
    path = tmp_path / "bomb.mcap"
    path.write_bytes(crafted(chunk))
    with pytest.raises(RecordingError, match=words):
        read_mcap_table(path)


def test_not_mcap_a_directory_a_fifo_and_a_missing_file_are_refused_in_one_line(tmp_path):
    (tmp_path / "text.mcap").write_text("time,tick\n")
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    (tmp_path / "dir.mcap").mkdir()
    for path, words in ((tmp_path / "text.mcap", "not a readable MCAP"), (fifo, "not a regular file"),
                        (tmp_path / "dir.mcap", "not a regular file"), (tmp_path / "no.mcap", "cannot open")):
        with pytest.raises(RecordingError, match=words):
            read_mcap_table(path)
        with pytest.raises(FrameLogError, match=words):
            McapFrameLog(path)
    for path in (tmp_path / "text.mcap", fifo):  # and the command says it in one line, exit 2
        replayed = rasidctl("replay", path, timeout=60)
        assert replayed.returncode == 2 and replayed.stderr.count("\n") == 1, replayed.stderr
        assert "Traceback" not in replayed.stderr


def test_a_file_without_rasidctls_metadata_is_not_replayed(tmp_path):
    path = tmp_path / "other.mcap"
    with path.open("wb") as handle:
        from mcap.writer import Writer

        writer = Writer(handle)
        writer.start()
        writer.finish()
    with pytest.raises(FrameLogError, match="not a rasidctl MCAP recording"):
        McapFrameLog(path)


@pytest.fixture(scope="module")
def small_recording(tmp_path_factory):
    """A short recording of every kind of message (ticks, frame records, events, truth), a few chunks."""
    from firmware_protocol import Camera, Frame, Status

    path = tmp_path_factory.mktemp("small") / "small.mcap"
    recorder = McapRecorder(path, meta={"format": 1, "controller": "vsc"})
    status = Status(tick=1, rx_frames=1, rx_bytes_invalid=0, rx_crc_errors=0, rx_unknown_types=0, rx_seq_gaps=0,
                    late_setpoints=0, missed_setpoints=0, watchdog_trips=0, rejected_commands=0, faults_total=0)
    for k in range(300):
        frames = [Frame(k, Camera(capture_tick=k, tip_um=k, quality=200, frame_index=k))] if k % 40 == 0 else []
        recorder.put_frames(Read(float(k), frames + ([Frame(k, status)] if k % 100 == 0 else [])))
        recorder.put(row(k))
    recorder.finish({"tick": list(range(300)), "x1": [0.0] * 300, "x2": [0.0] * 300, "force": [0.0] * 300},
                    lambda tick: (tick / 1000, 0.0, 0.0, 1, 1), {"exit_code": 0, "exit_reason": "test"})
    assert recorder.report()["rows"] == 300
    return path


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_damage_to_a_recording_is_read_or_refused_never_a_traceback(small_recording, tmp_path, data):
    original = small_recording.read_bytes()
    damaged = bytearray(original)
    for _ in range(data.draw(st.integers(1, 8))):
        position = data.draw(st.integers(0, len(damaged) - 1))
        damaged[position] = data.draw(st.integers(0, 255))
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged[:data.draw(st.integers(0, len(damaged)))]))
    try:
        read_mcap_table(path)
    except RecordingError as exc:
        assert "\n" not in str(exc)
    try:
        with McapFrameLog(path) as log:
            for _ in log.records():
                pass
    except FrameLogError as exc:
        assert "\n" not in str(exc)


def test_the_layouts_own_rendering_draws_every_signal_of_a_recording(runs, tmp_path):
    from rasidctl.output.layout_figure import render

    layout = __import__("pathlib").Path(__file__).resolve().parents[3] / "deploy" / "foxglove-layout.json"
    counts = render(layout, runs["run.mcap"][0], tmp_path / "layout.png")
    ticks = runs["run.mcap"][1]["ticks"]
    assert counts["/rasidctl/tick.x2"] == counts["/rasidctl/tick.force_limit"] == ticks
    assert counts["/rasidctl/truth.x2"] >= ticks and counts["/rasidctl/camera.tip"] > 50
    assert counts["/rasidctl/drive_status.late_setpoints"] > 10
    assert (tmp_path / "layout.png").stat().st_size > 10_000


# ------------------------------------------------- hostile messages (valid MCAP, bad JSON)


def written(path, ticks=(), truths=(), raw=()):
    """An MCAP file with rasidctl's channels holding the given messages (dicts, or raw bytes)."""
    from mcap.writer import Writer

    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start()
        ids = {}
        for topic in (channels.TICK, channels.TRUTH):
            schema = writer.register_schema(name=channels.SCHEMAS[topic][0], encoding="jsonschema",
                                            data=channels.schema_bytes(topic))
            ids[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema)
        for topic, items in ((channels.TICK, ticks), (channels.TRUTH, truths), (channels.TICK, raw)):
            for i, item in enumerate(items):
                data = item if isinstance(item, bytes) else json.dumps(item).encode()
                writer.add_message(ids[topic], log_time=i, data=data, publish_time=i)
        writer.finish()
    return path


GOOD_TICK = channels.tick_message(row(5), 100.0)


@pytest.mark.parametrize("data, words", [
    (b"[" * 100_000 + b"]" * 100_000, "not JSON"),
    (json.dumps({**GOOD_TICK, "x2": 10 ** 400}).encode(), "not a finite number"),
    (json.dumps({**GOOD_TICK, "t": 10 ** 400}).encode(), "not a finite number"),
    (json.dumps({**GOOD_TICK, "x2": float("inf")}).encode(), "not a finite number"),  # Infinity: json reads it
    (json.dumps({**GOOD_TICK, "force": "12"}).encode(), "not a finite number"),
    (json.dumps({**GOOD_TICK, "phase": ["run"]}).encode(), "known phase"),
    (json.dumps({**GOOD_TICK, "tick": -1}).encode(), "without its tick"),
    (b"\xff\xfe", "not JSON"),
    (b"[1, 2]", "not a JSON object"),
])
def test_a_hostile_tick_message_is_refused_in_one_line(tmp_path, data, words):
    with pytest.raises(RecordingError, match=words):
        read_mcap_table(written(tmp_path / "hostile.mcap", raw=[data]))


def test_a_hostile_truth_message_is_refused_in_one_line(tmp_path):
    for truth in ({"tick": 5, "x1": 10 ** 400}, {"tick": 5, "x1": 0.0, "x2": 0.0, "force": 0.0, "t": 1.0,
                                                  "phase": "run", "x_d": 0.0, "v_d": 0.0, "scored": float("nan")}):
        with pytest.raises(RecordingError, match="not a finite number|partial reference"):
            read_mcap_table(written(tmp_path / "truth.mcap", ticks=[GOOD_TICK], truths=[truth]))
        (tmp_path / "truth.mcap").unlink()


def test_ticks_crafted_to_make_the_truth_join_fill_gaps_are_bounded(tmp_path, monkeypatch):
    from rasidctl.runtime import mcap_read

    monkeypatch.setattr(mcap_read, "MAX_RECORDING_ROWS", 5000)
    ticks = [{**GOOD_TICK, "tick": 1000 * (i % 2)} for i in range(40)]  # each pair a gap of 999 to fill
    truths = [{"tick": k, "x1": 0.0, "x2": 0.0, "force": 0.0} for k in range(1000)]
    with pytest.raises(RecordingError, match="more rows than a recording may hold"):
        read_mcap_table(written(tmp_path / "gaps.mcap", ticks=ticks, truths=truths))


def test_an_uncompressed_chunk_shorter_than_it_declares_is_refused(tmp_path):
    path = tmp_path / "short.mcap"
    path.write_bytes(crafted(Chunk(compression="", data=b"\0" * 10, message_start_time=0, message_end_time=0,
                                   uncompressed_crc=0, uncompressed_size=1000)))
    with pytest.raises(RecordingError, match="not the one it declares"):
        read_mcap_table(path)


def test_a_bug_in_the_writer_ends_the_writing_says_so_and_never_reaches_the_tick(tmp_path, monkeypatch):
    def broken(row, force_limit=None):
        raise TypeError("a bug")

    monkeypatch.setattr(mcap_recorder, "encode_tick", broken)
    recorder = McapRecorder(tmp_path / "bug.mcap", meta={"format": 1})
    for k in range(100):
        recorder.put(row(k))  # never raises
    recorder.close()
    report = recorder.report()
    assert "telemetry writer failed: TypeError: a bug" in report["error"]
    assert report["rows"] == 0 and report["lost_rows"] == 100


def test_a_run_refused_at_the_start_keeps_its_summary_and_its_reason_in_the_file(tmp_path):
    master, slave = os.openpty()  # a tty this test holds open: the run refuses it as busy (exit 10)
    try:
        proc = rasidctl("run", "--json", "--device", os.ttyname(slave), "--record", tmp_path / "refused.mcap",
                        timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 10, proc.stderr[-1000:]
    kept = summary_of(tmp_path / "refused.mcap")
    assert kept["exit_code"] == 10 and "busy" in kept["exit_reason"]
    with (tmp_path / "refused.mcap").open("rb") as handle:
        events = [json.loads(m.data) for _s, _c, m in make_reader(handle).iter_messages(topics=[channels.EVENTS])]
    assert events[-1]["kind"] == "end" and events[-1]["level"] == channels.ERROR and "(exit 10)" in events[-1]["message"]


def test_a_whole_file_is_read_to_its_footer(small_recording):
    from rasidctl.runtime.mcap_read import McapFile

    with McapFile(small_recording) as file:
        for _ in file.records():
            pass
        assert file.complete and not file.truncated


_BY_KIND = {
    TIME: st.floats(0, 1e5),
    PHASE: st.integers(0, len(channels.PHASE_NAMES) - 1),
    INTEGER: st.integers(-(1 << 31), (1 << 32) - 1),
    NUMBER: st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 1.0)),
}


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[_BY_KIND[column.kind] for column in COLUMNS]).map(TickRow._make),
       st.one_of(st.none(), st.floats(1.0, 1000.0)))
def test_the_fast_tick_encoding_is_json_dumps_of_the_tick_message_byte_for_byte(row, force_limit):
    assert channels.encode_tick(row, force_limit) == channels.encode(channels.tick_message(row, force_limit))
