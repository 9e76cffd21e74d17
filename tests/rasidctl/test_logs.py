"""Logs an operator can filter: journald priorities, the level threshold, one final line per run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SNIPPET = ("import sys; from rasidctl.logs import configure, get_logger; "
           "configure(level=sys.argv[1]); log = get_logger(); "
           "log.debug('d'); log.info('i'); log.warning('w'); log.error('e')")


def _lines(tmp_path, level: str, journal: bool) -> list[str]:
    err = tmp_path / f"stderr-{level}-{journal}"
    with err.open("wb") as handle:
        st = os.fstat(handle.fileno())
        env = dict(os.environ)
        env.pop("JOURNAL_STREAM", None)
        if journal:  # what systemd sets when stderr is its stream (sd-daemon(3))
            env["JOURNAL_STREAM"] = f"{st.st_dev}:{st.st_ino}"
        subprocess.run([sys.executable, "-c", SNIPPET, level], stderr=handle, env=env, check=True, timeout=60)
    return err.read_text().splitlines()


def test_on_the_journal_every_line_carries_its_syslog_priority(tmp_path):
    lines = _lines(tmp_path, "debug", journal=True)
    assert [line[:3] for line in lines] == ["<7>", "<6>", "<4>", "<3>"]
    assert json.loads(lines[3][3:])["event"] == "e"


def test_elsewhere_no_prefix_and_a_stream_that_is_not_ours_is_not_the_journal(tmp_path):
    lines = _lines(tmp_path, "debug", journal=False)
    assert len(lines) == 4 and all(line.startswith("{") for line in lines)


def test_the_log_level_is_a_threshold(tmp_path):
    lines = _lines(tmp_path, "warning", journal=True)
    assert [line[:3] for line in lines] == ["<4>", "<3>"]


def test_a_standalone_run_ends_with_one_canonical_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--clock", "lockstep", "--cycles", "1",
                           "--json"], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    ends = [json.loads(line) for line in done.stderr.splitlines() if '"run end"' in line]
    assert len(ends) == 1
    end = ends[0]
    assert end["level"] == "info" and end["exit_code"] == 0 and end["cause"] == "trajectory complete"
    assert end["tip_mse_mm2"] == json.loads(done.stdout)["tip_mse_mm2"] and end["missed_ticks"] == 0


def test_a_run_that_cannot_start_ends_with_an_error_line_naming_its_cause(tmp_path):
    done = subprocess.run([sys.executable, "-m", "rasidctl", "run", "--device", str(tmp_path / "none"),
                           "--log-level", "error"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 10
    records = [json.loads(line) for line in done.stderr.splitlines() if line.startswith("{")]
    assert records and all(r["level"] == "error" for r in records)  # the threshold: no info lines
    ends = [r for r in records if r["event"] == "run end"]
    assert len(ends) == 1 and ends[0]["exit_code"] == 10 and "none" in ends[0]["cause"]


def test_log_lines_go_to_the_stderr_of_the_moment_even_after_the_configured_one_is_closed(monkeypatch):
    import io

    from rasidctl.logs import configure, get_logger

    first = io.StringIO()
    monkeypatch.setattr("sys.stderr", first)
    configure(level="info", json_output=True, journal=False)
    get_logger().info("one")
    first.close()  # e.g. a captured stream a test runner has finished with
    second = io.StringIO()
    monkeypatch.setattr("sys.stderr", second)
    get_logger().info("two")
    assert '"event": "two"' in second.getvalue()
