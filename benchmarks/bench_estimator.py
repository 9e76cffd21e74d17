"""Per-tick cost of the multirate estimator against a plain filterpy baseline.

Run as a script (``python benchmarks/bench_estimator.py``); prints a markdown
table.  Both filters run the same model on the same measurement stream
(encoder + accelerometer every tick, a 30 Hz camera): ours with the camera
frames delayed 25 ticks and fused at their capture tick, the baseline
(filterpy 2.0.0 ``KalmanFilter``, predict + one 2-row update per tick, plus a
camera update on capture ticks) with no delay handling at all.  Ticks are
split into normal ticks and camera-arrival ticks.

Goal (issue 4): p99 ≤ 50 µs per tick including camera fusion, and ≤ 0.5×
the baseline.
"""

from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from rasidctl.config import load_config
from rasidctl.estimator import build_estimator

DELAY = 25


def is_capture(k: int) -> bool:
    return math.floor(k * 30 / 1000) > math.floor((k - 1) * 30 / 1000)


def percentiles(samples):
    return np.percentile(samples, 50), np.percentile(samples, 99)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=30_000)
    args = parser.parse_args()
    config = load_config()
    est = build_estimator(config)
    model = est.model
    rng = np.random.default_rng(0)
    n = args.ticks
    # a measurement stream consistent with the model: truth driven by a force
    force = 20.0 * np.sin(np.arange(n) * 0.01) + rng.normal(0.0, 2.0, n)
    truth = np.zeros((n, 4))
    for k in range(1, n):
        truth[k] = model.phi @ truth[k - 1] + model.g0 * force[k - 1] + model.g1 * force[k]
    enc = truth[:, 0] + math.sqrt(model.r_encoder) * rng.standard_normal(n)
    acc = truth @ model.h_accel + model.d_accel * force + math.sqrt(model.r_accel) * rng.standard_normal(n)
    cam = truth[:, 1] + math.sqrt(model.r_camera) * rng.standard_normal(n)

    gc.collect()
    gc.freeze()
    clock = time.perf_counter_ns

    def run_ours(predict_captures: bool):
        normal, camera = [], []
        est.reset(np.zeros(4), tick=0)
        if not predict_captures:  # force the exact fallback: every frame replays
            est.schedule.expects = lambda tick: False
        for k in range(1, n):
            arrival = k - DELAY > 0 and is_capture(k - DELAY)
            e, a, f, c = float(enc[k]), float(acc[k]), float(force[k]), float(cam[k - DELAY])
            t0 = clock()
            est.step(k, e, a, f)
            if arrival:
                est.add_camera(k - DELAY, c)
            elapsed = (clock() - t0) / 1000.0
            (camera if arrival else normal).append(elapsed)
        return normal, camera

    replay_normal, replay_camera = run_ours(predict_captures=False)
    replays_forced = est.stats["replays"]
    ours_normal, ours_camera = run_ours(predict_captures=True)

    kf = KalmanFilter(dim_x=4, dim_z=2, dim_u=2)
    kf.F, kf.B, kf.Q = model.phi, np.column_stack([model.g0, model.g1]), model.q
    kf.H = np.vstack([[1.0, 0, 0, 0], model.h_accel])
    kf.R = np.diag([model.r_encoder, model.r_accel])
    h_cam, r_cam = np.array([[0, 1.0, 0, 0]]), np.array([[model.r_camera]])
    base_normal, base_camera = [], []
    for k in range(1, n):
        capture = is_capture(k)
        z = np.array([enc[k], acc[k] - model.d_accel * force[k]])
        u = np.array([force[k - 1], force[k]])
        t0 = clock()
        kf.predict(u=u)
        kf.update(z)
        if capture:
            kf.update(np.array([cam[k]]), R=r_cam, H=h_cam)
        elapsed = (clock() - t0) / 1000.0
        (base_camera if capture else base_normal).append(elapsed)
    gc.unfreeze()

    ours_all = ours_normal + ours_camera
    base_all = base_normal + base_camera
    outliers = est.stats["encoder_outliers"] + est.stats["accel_outliers"]
    print(f"{n} ticks, {len(ours_camera)} camera arrivals; replays: {est.stats['replays']}, "
          f"fused in O(1): {est.stats['camera_fused']}, 1 kHz outliers: {outliers}")
    print()
    print("| filter | normal p50 [µs] | normal p99 | camera p50 | camera p99 | all ticks p99 |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, normal, camera, every in (
        ("rasidctl MultirateEstimator (delayed camera)", ours_normal, ours_camera, ours_all),
        (f"same, captures not predicted ({replays_forced} replays)", replay_normal, replay_camera,
         replay_normal + replay_camera),
        ("filterpy KalmanFilter baseline (no delay)", base_normal, base_camera, base_all),
    ):
        (n50, n99), (c50, c99) = percentiles(normal), percentiles(camera)
        print(f"| {name} | {n50:.1f} | {n99:.1f} | {c50:.1f} | {c99:.1f} | {np.percentile(every, 99):.1f} |")
    print()
    ratio50 = np.percentile(ours_all, 50) / np.percentile(base_all, 50)
    ratio99 = np.percentile(ours_all, 99) / np.percentile(base_all, 99)
    print(f"ours / baseline: p50 {ratio50:.2f}×, p99 {ratio99:.2f}×")


if __name__ == "__main__":
    main()
