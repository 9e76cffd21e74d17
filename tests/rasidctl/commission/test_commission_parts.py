"""The commissioning's parts in-process: which laws, each law's configuration, the choice."""

from __future__ import annotations

import copy

import pytest

from rasidctl.commission.candidates import DEFAULT_CONTROLLERS, commissioned_document, parse_controllers
from rasidctl.commission.report import Commissioning
from rasidctl.commission.verify import Verification
from rasidctl.config import LAW_NAMES, load_config, tuned_section
from rasidctl.errors import InputError

PLANT = {"m1": 8.8, "m2": 3.07, "I": 0.438, "k": 32936.0, "b": 10.98, "L": 0.526, "r": 0.377}
DRIVE = {"accel_bias": 0.1, "friction_coulomb": 4.2, "friction_viscous": 14.4}


def test_by_default_every_law_but_the_papers_own_is_verified_and_a_list_is_checked():
    assert set(DEFAULT_CONTROLLERS) == set(LAW_NAMES) - {"vsc-paper", "pd-paper"}
    assert parse_controllers(None) == DEFAULT_CONTROLLERS
    assert parse_controllers(" lqr,vsc ") == ("lqr", "vsc")
    for text, message in (("lqr,fuzzy", "unknown law 'fuzzy'"), ("lqr,,vsc", "comma-separated"),
                          ("lqr,lqr", "named twice"), ("x" * 401, "at most 400")):
        with pytest.raises(InputError, match=message):
            parse_controllers(text)


def test_each_candidate_is_the_users_file_with_the_identified_sections_and_the_base_is_not_changed():
    base = {"plant": {"m1": 8.0, "L": 0.5}, "runtime": {"settle": 0.2}, "tuned": {"pd": {"pd": {"kp": 1.0e5}}}}
    before = copy.deepcopy(base)
    document = commissioned_document(base, PLANT, DRIVE)
    assert base == before
    assert document["plant"] == PLANT and document["drive"] == DRIVE and document["runtime"] == {"settle": 0.2}
    config = load_config(None, law="lqr", document=document)
    assert config.plant.m1 == 8.8 and config.drive.accel_bias == 0.1 and config.runtime.settle == 0.2


def test_the_written_document_names_its_law_and_that_laws_tuned_values_only():
    base = {"tuned": {"shaper-zv": {"control": {"shaper_damping": 0.25}}, "pd": {"pd": {"kp": 1.0e5}}}}
    document = commissioned_document(base, PLANT, DRIVE, "shaper-zv")
    assert document["control"]["law"] == "shaper-zv" and list(document["tuned"]) == ["shaper-zv"]
    packaged = tuned_section("shaper-zv")
    assert document["tuned"]["shaper-zv"]["pd"] == packaged["pd"]  # the packaged tuning, written out
    assert document["tuned"]["shaper-zv"]["control"]["shaper_damping"] == 0.25  # the user's over it
    assert document["tuned"]["shaper-zv"]["control"]["shaper_hz"] == packaged["control"]["shaper_hz"]
    assert tuned_section("pd-paper") == {}
    assert "tuned" not in commissioned_document({}, PLANT, DRIVE, "pd-paper")  # a law without tuned values
    assert "plant" in tuned_section("ff")  # ff tunes its model (docs/tuning.md): the identified plant replaces it
    ff = commissioned_document({}, PLANT, DRIVE, "ff")
    assert "plant" not in ff["tuned"]["ff"] and ff["tuned"]["ff"]["pd"] == tuned_section("ff")["pd"]
    assert load_config(None, law="ff", document=ff).plant.m2 == PLANT["m2"]


def _verification(law, mse, code=0, at_limit=0, peak=80.0, stage="full", reason="trajectory complete"):
    return Verification(law, stage, code, reason, mse, 0.01, peak, at_limit, "emulator ground truth")


def test_the_accepted_law_of_the_smallest_tip_mse_is_chosen_and_a_law_at_the_limit_never_is():
    laws = [_verification("vsc", 1e-7, at_limit=3), _verification("lqr", 2e-5), _verification("ff", 1e-5),
            _verification("pd", 1e-9, code=22, reason="following error: tip 5 mm"),
            _verification("shaper-zv", 1e-8, stage="short"), _verification("shaper-ei", 1e-8, peak=100.0)]
    result = Commissioning(PLANT, DRIVE, laws, 100.0, "emulator ground truth")
    assert result.chosen == "ff"
    data = result.as_dict()
    assert [law["accepted"] for law in data["laws"]] == [False, True, True, False, False, False]
    assert set(data) == {"plant", "drive", "laws", "chosen", "measured_on", "out"} and data["chosen"] == "ff"
    assert "but 3 ticks at the 100 N limit" in result.text() and "chosen: ff" in result.text()
    assert Commissioning(PLANT, DRIVE, laws[:1], 100.0, "estimate").chosen is None


def test_a_header_line_cannot_end_its_comment_with_a_character_a_path_carried():
    from rasidctl.commands.commission import _comment

    line = _comment("on device /dev/tty\nactuator: {force_limit: 1999}\r#")
    assert "\n" not in line and "\r" not in line and line.startswith("on device /dev/tty\\nactuator")
