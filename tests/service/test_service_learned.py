"""The service's store of learned corrections (rasidctl/service/learned.py): its key and its bounds."""

from __future__ import annotations

import dataclasses

from rasidctl.config import load_config
from rasidctl.runtime.job import plan_job
from rasidctl.service.learned import MAX_MOVES, LearnedStore, move_key

LEARN = {"control": {"learning": {"enabled": True}}}


def _planned(trajectory="55mm", law="lqr", cycles=2, document=LEARN):
    config = load_config(None, law=law, document=document)
    return plan_job(config, trajectory, law, cycles=cycles)


def _summary(estimate=5.0, state="learning"):
    return {"learning": {"state": state, "learned": {"estimate_N": estimate, "sd_N": 2.0, "cycles": 4}}}


def test_the_key_is_the_move_the_law_and_the_configuration_not_the_cycles():
    assert move_key(_planned(cycles=2)) == move_key(_planned(cycles=5))
    assert move_key(_planned()) != move_key(_planned(law="ff"))
    assert move_key(_planned()) != move_key(_planned(trajectory="10mm"))
    assert move_key(_planned()) != move_key(_planned(document={"control": {"learning": {"enabled": True,
                                                                                       "gain": 0.5}}}))


def _smooth_move(path, distance: float) -> None:
    """A rest, a cosine move of ``distance`` [m] over 1 s, a rest: t, x_d, v_d, a_d every 10 ms."""
    import math

    rows = ["t,x_d,v_d,a_d"]
    for i in range(301):
        t = i * 0.01
        s = min(max(t - 1.0, 0.0), 1.0)
        moving = 0.0 < t - 1.0 < 1.0
        x = distance * (1 - math.cos(math.pi * s)) / 2
        v = distance * math.pi / 2 * math.sin(math.pi * s) if moving else 0.0
        a = distance * math.pi ** 2 / 2 * math.cos(math.pi * s) if moving else 0.0
        rows.append(f"{t:.2f},{x!r},{v!r},{a!r}")
    path.write_text("\n".join(rows) + "\n")


def test_a_csv_rewritten_under_the_same_name_is_another_move(tmp_path):
    path = tmp_path / "move.csv"
    _smooth_move(path, 0.02)
    first = move_key(_planned(trajectory=str(path), cycles=None))
    _smooth_move(path, 0.01)
    assert move_key(_planned(trajectory=str(path), cycles=None)) != first


def test_a_job_starts_where_the_last_of_its_move_left_and_a_frozen_learning_is_forgotten():
    store, planned = LearnedStore(), _planned()
    assert store.start(planned) is planned  # nothing learned yet
    store.keep(planned, _summary(5.0))
    assert store.start(planned).learned.estimate == 5.0
    assert store.start(_planned(law="ff")).learned is None
    store.keep(planned, _summary(7.0, state="frozen: …"))
    assert store.start(planned).learned is None
    store.keep(planned, {"learning": {"state": "learning", "learned": {"estimate_N": float("nan"), "sd_N": 1.0,
                                                                       "cycles": 1}}})
    assert store.start(planned).learned is None and store.describe() == []


def test_the_store_keeps_the_newest_moves_only():
    store = LearnedStore()
    base = _planned()
    for i in range(MAX_MOVES + 5):
        planned = dataclasses.replace(base, trajectory_text=f"move {i}")
        store.keep(planned, _summary(float(i)))
    kept = store.describe()
    assert len(kept) == MAX_MOVES and kept[-1]["estimate_N"] == float(MAX_MOVES + 4)
    assert store.start(_planned(document={})) is not None  # a job without learning: as it is
