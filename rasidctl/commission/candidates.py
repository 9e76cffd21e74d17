"""The configuration each law is verified with: the user's, with the identified plant and drive.

Every law gets the same identification (the ``plant:`` and ``drive:``
sections ``rasidctl identify`` measured) and keeps its own tuned values (the
packaged ``tuned:`` section, or the user's): the comparison stays fair, and
the commissioned law differs from the shipped one only in what was measured.
"""

from __future__ import annotations

import copy

from rasidctl.config import LAW_NAMES, TUNED_KEY, tuned_section
from rasidctl.errors import InputError

#: The laws ``rasidctl commission`` verifies unless ``--controllers`` says otherwise: all but
#: the paper's own (``vsc-paper``, ``pd-paper``: baselines, not candidates for a machine).
DEFAULT_CONTROLLERS = tuple(name for name in LAW_NAMES if name not in ("vsc-paper", "pd-paper"))


def parse_controllers(text: str | None) -> tuple:
    """``--controllers vsc,lqr`` → ``("vsc", "lqr")`` (default :data:`DEFAULT_CONTROLLERS`).

    Raises
    ------
    InputError
        (exit 2) Empty, too long, an unknown name (the choices are listed) or a name twice.
    """
    if text is None:
        return DEFAULT_CONTROLLERS
    if len(text) > 400:
        raise InputError("--controllers: expected at most 400 characters")
    names = [name.strip() for name in text.split(",")]
    if not names or any(not name for name in names):
        raise InputError(f"--controllers: expected comma-separated law names, got {text!r}")
    unknown = [name for name in names if name not in LAW_NAMES]
    if unknown:
        raise InputError(f"--controllers: unknown law {unknown[0]!r}; expected some of {', '.join(LAW_NAMES)}")
    if len(set(names)) != len(names):
        raise InputError("--controllers: a law is named twice")
    return tuple(names)


def commissioned_document(base: dict, plant: dict, drive: dict, law: str | None = None) -> dict:
    """A law's configuration document on the identified machine.

    Parameters
    ----------
    base : dict
        The user's file, as read (not changed).
    plant, drive : dict
        The identified ``plant:`` and ``drive:`` sections (over the file's).
    law : str, optional
        For the written file: its ``control.law``, with that law's tuned values written out (the
        packaged ones under the file's own) but its tuned model (``plant:``, which the identified
        plant replaces), and the other laws' dropped.

    Returns
    -------
    dict
        The document ``load_config(document=…)`` takes, and ``rasidctl run --config`` runs as verified.
    """
    document = copy.deepcopy(base)
    document["plant"] = {**document.get("plant", {}), **plant}
    document["drive"] = {**document.get("drive", {}), **drive}
    if law is not None:
        control = document.setdefault("control", {})
        control["law"] = law
        tuned = document.setdefault(TUNED_KEY, {})
        tuned[law] = _merged(tuned_section(law), tuned.get(law, {}))
        tuned[law].pop("plant", None)  # a law's tuned model of the packaged beam: the identified plant replaces it
        for other in [name for name in tuned if name != law]:
            del tuned[other]  # (only the law that runs: the file says what it runs, nothing else)
        if not tuned[law]:
            del tuned[law]
        if not tuned:
            del document[TUNED_KEY]
    return document


def _merged(low: dict, high: dict) -> dict:
    """``high`` over ``low``, section by section."""
    out = copy.deepcopy(low)
    for key, value in high.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
