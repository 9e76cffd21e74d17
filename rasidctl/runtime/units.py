"""Device units ↔ SI, from the constants the drive announces (HELLO_ACK).

This is the only place that knows the wire's units (docs/protocol.md §3)::

    x1 [m]    = encoder counts · encoder_nm_per_count · 1e-9
    a  [m/s²] = accel_raw · accel_ng_per_lsb · 1e-9 · 9.80665
    F  [N]    = force_mn · 1e-3
    x2 [m]    = tip_um · 1e-6
    setpoint counts = round(r [m] / (encoder_nm_per_count · 1e-9))
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_protocol import SensorLimits

STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class DeviceUnits:
    """Scale factors of one drive."""

    metres_per_count: float
    accel_per_lsb: float  # m/s² per LSB
    accel_range: float  # m/s²
    force_limit: float  # N
    travel_min: float  # m
    travel_max: float  # m
    #: plausible SENSOR values in device units (docs/protocol.md §11 "valid")
    limits: SensorLimits | None = None

    #: SENSOR.force_mn, SETPOINT.force_ff_mn: newtons per millinewton
    NEWTON_PER_MN = 1e-3
    #: CAMERA.tip_um: metres per micrometre
    METRE_PER_UM = 1e-6

    @classmethod
    def from_hello_ack(cls, ack) -> "DeviceUnits":
        return cls(
            metres_per_count=ack.encoder_nm_per_count * 1e-9,
            accel_per_lsb=ack.accel_ng_per_lsb * 1e-9 * STANDARD_GRAVITY,
            accel_range=ack.accel_range_mg * 1e-3 * STANDARD_GRAVITY,
            force_limit=ack.force_limit_mn * 1e-3,
            travel_min=ack.travel_min_counts * ack.encoder_nm_per_count * 1e-9,
            travel_max=ack.travel_max_counts * ack.encoder_nm_per_count * 1e-9,
            limits=SensorLimits.from_hello_ack(ack),
        )

    def base_position(self, counts: int) -> float:
        return counts * self.metres_per_count

    @staticmethod
    def force(millinewton: int) -> float:
        return millinewton * DeviceUnits.NEWTON_PER_MN

    @staticmethod
    def tip_position(micrometre: int) -> float:
        return micrometre * DeviceUnits.METRE_PER_UM

    @staticmethod
    def millinewton(newton: float) -> int:
        return round(newton * 1000.0)
