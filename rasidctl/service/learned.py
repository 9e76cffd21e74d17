"""The learning's estimates the service carries from job to job (``control.learning``).

A service's jobs are often a few cycles of the same move, and the learning needs tens of
cycles (docs/learning.md): each job starts where the last job of the same move, law and
configuration left it (:class:`rasidctl.method.learning.Learned`), and a job of another
move, law or configuration starts from the model. The store is bounded
(:data:`MAX_MOVES`, the oldest forgotten first) and lives as long as the service.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json

from rasidctl.config import config_to_dict
from rasidctl.errors import InputError
from rasidctl.method.learning import Learned

#: Moves (move × law × configuration) whose estimate the service keeps.
MAX_MOVES = 16


def move_key(planned) -> str:
    """What a learned correction belongs to: the law, the move (as sampled: a CSV file rewritten
    under the same name is another move) and the whole configuration (the plant, the drive, the
    gains, the learning's own settings), without the cycles."""
    config = config_to_dict(planned.config)
    config.get("trajectory", {}).pop("cycles", None)
    text = json.dumps({"law": planned.law.name, "trajectory": planned.trajectory_text, "config": config},
                      sort_keys=True, default=str)
    digest = hashlib.sha256(text.encode())
    first = planned.learning.cycle_starts[1] if planned.learning.cycles > 1 else planned.learning.tip.size
    digest.update(planned.learning.tip[:first + planned.learning.update_before].tobytes())  # the first cycle's move
    return digest.hexdigest()


class LearnedStore:
    """One :class:`Learned` per move, the newest :data:`MAX_MOVES`."""

    def __init__(self) -> None:
        self._by_key: collections.OrderedDict[str, tuple[str, str, Learned]] = collections.OrderedDict()

    def start(self, planned):
        """``planned`` with the learning's start for its move (itself when it does not learn, or
        when nothing of its move was learned yet)."""
        if planned.learning is None:
            return planned
        kept = self._by_key.get(move_key(planned))
        return planned if kept is None else dataclasses.replace(planned, learned=kept[2])

    def keep(self, planned, summary: dict) -> None:
        """Where the job left its move's learning; a learning that froze is forgotten (the next
        job starts from the model)."""
        learning = summary.get("learning")
        if planned.learning is None or not isinstance(learning, dict) or "learned" not in learning:
            return
        key = move_key(planned)
        if learning.get("state") != "learning":
            self._by_key.pop(key, None)
            return
        try:
            learned = Learned.from_dict(learning["learned"], "the job's summary")
        except InputError:
            self._by_key.pop(key, None)
            return
        self._by_key[key] = (planned.law.name, planned.trajectory_text, learned)
        self._by_key.move_to_end(key)
        while len(self._by_key) > MAX_MOVES:
            self._by_key.popitem(last=False)

    def describe(self) -> list:
        """For ``status``: each kept move's law, trajectory and estimate."""
        return [{"controller": law, "trajectory": trajectory, **learned.as_dict()}
                for law, trajectory, learned in self._by_key.values()]
