"""Sequence tracking: gaps, duplicates, late frames, wrap-around, restarts."""

from hypothesis import given, settings, strategies as st

from firmware_protocol import SeqEvent, SequenceCounter, SequenceTracker, tick_delta, wrap_delta


def run(seqs, **kw):
    t = SequenceTracker(**kw)
    return [t.observe(s) for s in seqs], t


def test_consecutive_numbers_are_in_order_across_the_wrap():
    events, t = run([65534, 65535, 0, 1])
    assert events == [SeqEvent.FIRST] + [SeqEvent.IN_ORDER] * 3
    assert (t.gaps, t.lost, t.duplicates) == (0, 0, 0)


def test_gap_across_the_wrap_counts_the_missing_frames():
    events, t = run([65533, 2])
    assert events[1] is SeqEvent.GAP
    assert (t.gaps, t.lost, t.last_lost) == (1, 4, 4)     # 65534, 65535, 0, 1


def test_repeat_of_the_last_frame_is_a_duplicate():
    events, t = run([5, 6, 6])
    assert events[2] is SeqEvent.DUPLICATE and t.duplicates == 1


def test_repeat_of_an_older_frame_inside_the_window_is_a_duplicate():
    events, t = run([5, 6, 7, 8, 6])
    assert events[-1] is SeqEvent.DUPLICATE and t.lost == 0


def test_lost_frame_arriving_late_is_late_and_no_longer_lost():
    events, t = run([5, 7, 6])
    assert events == [SeqEvent.FIRST, SeqEvent.GAP, SeqEvent.LATE]
    assert (t.gaps, t.lost, t.late) == (1, 0, 1)
    assert t.observe(6) is SeqEvent.DUPLICATE


def test_frame_from_before_the_first_one_is_not_counted_as_recovered():
    events, t = run([10, 8])
    assert events[1] is SeqEvent.DUPLICATE and t.lost == 0 and t.late == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 65535), max_size=200))
def test_lost_count_never_goes_negative_for_any_arrival_order(seqs):
    t = SequenceTracker()
    for s in seqs:
        t.observe(s)
        assert t.lost >= 0


def test_far_behind_number_means_the_sender_restarted():
    events, t = run([10000, 10001, 0, 1])
    assert events[2:] == [SeqEvent.RESYNC, SeqEvent.IN_ORDER]
    assert t.resyncs == 1 and t.lost == 0


def test_reset_makes_the_next_number_first():
    t = SequenceTracker()
    t.observe(10)
    t.reset()
    assert t.observe(500) is SeqEvent.FIRST
    assert t.gaps == 0


def test_counter_wraps_at_16_bits():
    c = SequenceCounter(start=65535)
    assert [c.next() for _ in range(3)] == [65535, 0, 1]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 65535), st.lists(st.booleans(), min_size=1, max_size=400))
def test_lost_count_equals_frames_dropped_from_a_wrapping_stream(start, keep):
    # Frames are numbered from `start`; a False drops that frame. Drops before
    # the first kept frame and after the last are invisible to the receiver.
    sent = [(start + i) & 0xFFFF for i in range(len(keep))]
    received = [s for s, k in zip(sent, keep) if k]
    t = SequenceTracker()
    for s in received:
        t.observe(s)
    if received:
        first, last = keep.index(True), len(keep) - 1 - keep[::-1].index(True)
        assert t.lost == keep[first:last + 1].count(False)
        assert t.duplicates == t.late == t.resyncs == 0


def test_wrap_delta_is_signed_and_symmetric():
    assert tick_delta(5, 0xFFFFFFFE) == 7
    assert tick_delta(0xFFFFFFFE, 5) == -7
    assert wrap_delta(0, 0x8000, 1 << 16) == -0x8000
    assert wrap_delta(3, 3, 1 << 16) == 0
