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
from rasidctl.percentiles import percentile  # nearest rank, as every table of rasidctl

DELAY = 25


def is_capture(k: int) -> bool:
    return math.floor(k * 30 / 1000) > math.floor((k - 1) * 30 / 1000)


def percentiles(samples):
    return percentile(samples, 50), percentile(samples, 99)


#: The paper's filter: Table 2's variances, four states (``tuned.vsc-paper``).
PAPER_FILTER = {"estimator": {"measurement_variances": [2.08e-12, 2.41e-3, 2.03e-9], "disturbance_noise": 0.0}}


def bench(est, n: int, rng) -> dict:
    """Per-tick times of ``est`` (delayed camera, and with every frame replayed) and of a filterpy
    baseline of the same size; the stats of the normal run."""
    model = est.model
    dim = model.n
    # a measurement stream consistent with the model: truth driven by a force
    force = 20.0 * np.sin(np.arange(n) * 0.01) + rng.normal(0.0, 2.0, n)
    truth = np.zeros((n, dim))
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
        expects = est.schedule.expects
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
        est.schedule.expects = expects
        return normal, camera

    replay = run_ours(predict_captures=False)
    replays_forced = est.stats["replays"]
    ours = run_ours(predict_captures=True)

    kf = KalmanFilter(dim_x=dim, dim_z=2, dim_u=2)
    kf.F, kf.B, kf.Q = model.phi, np.column_stack([model.g0, model.g1]), model.q
    kf.H = np.vstack([np.eye(dim)[0], model.h_accel])
    kf.R = np.diag([model.r_encoder, model.r_accel])
    h_cam, r_cam = np.eye(dim)[[1]], np.array([[model.r_camera]])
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
    return {"ours": ours, "replay": replay, "base": (base_normal, base_camera), "replays_forced": replays_forced,
            "stats": dict(est.stats)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=30_000)
    args = parser.parse_args()
    n = args.ticks
    filters = (("4 states, Table 2 (the paper's; vsc-paper)", load_config(overrides=[("bench", PAPER_FILTER)])),
               ("5 states, disturbance force (the default)", load_config()))
    print("| filter | normal p50 [µs] | normal p99 | camera p50 | camera p99 | all ticks p99 | ours / baseline p50, p99 |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    notes = []
    for label, config in filters:
        est = build_estimator(config)
        result = bench(est, n, np.random.default_rng(0))
        (on, oc), (rn, rc), (bn, bc) = result["ours"], result["replay"], result["base"]
        ours_all, base_all = on + oc, bn + bc
        ratio50 = percentile(ours_all, 50) / percentile(base_all, 50)
        ratio99 = percentile(ours_all, 99) / percentile(base_all, 99)
        for name, normal, camera, ratio in (
            (f"{label}: MultirateEstimator (delayed camera)", on, oc, f"{ratio50:.2f}×, {ratio99:.2f}×"),
            (f"{label}: captures not predicted ({result['replays_forced']} replays)", rn, rc, ""),
            (f"{label}: filterpy KalmanFilter baseline (no delay)", bn, bc, ""),
        ):
            (n50, n99), (c50, c99) = percentiles(normal), percentiles(camera)
            every = normal + camera
            print(f"| {name} | {n50:.1f} | {n99:.1f} | {c50:.1f} | {c99:.1f} | {percentile(every, 99):.1f} | {ratio} |")
        stats = result["stats"]
        notes.append(f"{label}: {n} ticks, {len(oc)} camera arrivals; replays {stats['replays']}, fused in O(1) "
                     f"{stats['camera_fused']}, 1 kHz outliers {stats['encoder_outliers'] + stats['accel_outliers']}")
    print()
    for note in notes:
        print(note)


if __name__ == "__main__":
    main()
