"""Doubles of the drive for the runtime's in-process tests: its HELLO_ACK and a link that keeps what is sent."""

from __future__ import annotations

from firmware_protocol import HelloAck

#: A 1.0 drive with the defaults' constants (and a camera), as it would answer HELLO.
ACK = HelloAck(
    version_major=1, version_minor=0, accepted=1, session=7, device_serial=1, device_name="TEST",
    tick_rate_hz=1000, pd_rate_hz=10000, encoder_nm_per_count=1000, accel_ng_per_lsb=122070,
    accel_range_mg=4000, watchdog_ticks=5, force_limit_mn=100000, kp_n_per_m=150000.0,
    kd_ns_per_m=1200.0, travel_min_counts=-50000, travel_max_counts=150000, camera_rate_mhz=30000,
    camera_delay_us=25000,
)


class FakeLink:
    """A link that sends nothing: every message kept in :attr:`sent`, in order."""

    def __init__(self):
        self.sent = []

    def send(self, message):
        self.sent.append(message)
        return True

    def send_values(self, cls, *values):
        self.sent.extend(cls.from_wire_values(v) for v in values)
        return len(values)

    def stats(self):
        return {}
