"""Scenario files are read strictly: unknown keys, wrong types, unbounded durations and files that
are not YAML text are refused with a one-line message naming the key (rbt_sim_plant.core.scenario)."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
import yaml
from rbt_sim_plant.core.axle import load_axle_scenario
from rbt_sim_plant.core.errors import ScenarioError
from rbt_sim_plant.core.scenario import MAX_DURATION_S, load_scenario, scenario_from_dict


def _sc(text: str) -> object:
    return scenario_from_dict(yaml.safe_load(text))


@pytest.mark.parametrize(("text", "key"), [
    ("scenario: {duration_s: 4, duraton_s: 3}", "scenario.duraton_s: unknown key"),
    ("scenario: {duration_s: 4, motor: {enabled_at_start: true, enable_at: 1}}", "motor.enable_at: unknown key"),
    ("scenario: {duration_s: 4, motor: {events: [{t_s: 1, enable: false}]}}", r"motor.events\[0\].enable: unknown"),
    ("scenario: {duration_s: 4, wheel: {present: true}}", "wheel.present: unknown key"),
    ("scenario: {duration_s: 4, initial: {roller_omega: 3}}", "initial.roller_omega: unknown key"),
    ("scenario: {duration_s: 4, brake: {start: 2}}", "brake.start: unknown key"),
    ("scenario: {duration_s: 4, brake: {profile: {type: ramp, to_nm: 1, duration_s: 1, slope: 2}}}",
     "brake.profile.slope: unknown key"),
    ("scenario: {duration_s: 4, brake: {profile: {type: step, torque_nm: 1, duration_s: 1}}}",
     "brake.profile.duration_s: unknown key"),
    ("scenario: {duration_s: 4, brake: {profile: {type: segments, segments: [{ramp: {to_nm: 1, time_s: 1}}]}}}",
     r"segments\[0\].ramp.time_s: unknown key"),
])
def test_unknown_keys_are_refused_by_name(text: str, key: str) -> None:
    with pytest.raises(ScenarioError, match=key):
        _sc(text)


@pytest.mark.parametrize(("text", "key"), [
    ("scenario: {duration_s: true}", "duration_s = True"),  # a bool is not 1 s
    ("scenario: {duration_s: '4'}", "duration_s = '4'"),
    ("scenario: {}", "duration_s: missing"),
    ("scenario: {duration_s: 4, brake: {profile: {type: step, torque_nm: true}}}", "torque_nm = True"),
    ("scenario: {duration_s: 4, brake: {profile: {type: points, points: [[0, '5']]}}}", r"points\[0\]\[1\] = '5'"),
    ("scenario: {duration_s: 4, motor: {enabled_at_start: 1}}", "enabled_at_start = 1"),
    ("scenario: {duration_s: 4, motor: [1, 2]}", "motor = "),
    ("scenario: {duration_s: 4, wheel: {events: {t_s: 1}}}", "wheel.events = "),
    ("scenario: {duration_s: 4, name: 7}", "scenario.name = 7"),
    ("scenario: {duration_s: 4, brake: {profile: [ramp]}}", "brake.profile = "),
])
def test_wrong_types_are_refused(text: str, key: str) -> None:
    with pytest.raises(ScenarioError, match=key):
        _sc(text)


def test_duration_is_bounded() -> None:
    # an integer 1e9 s ran until the disk was full; the bound is an hour (module doc)
    assert MAX_DURATION_S == 3600.0
    with pytest.raises(ScenarioError, match=r"duration_s = 1e\+09: allowed \[0, 3600\] s"):
        _sc("scenario: {duration_s: 1000000000}")
    with pytest.raises(ScenarioError, match="allowed"):
        _sc("scenario: {duration_s: -1.0}")
    assert _sc("scenario: {duration_s: 3600.0}").duration_s == 3600.0  # type: ignore[attr-defined]
    assert _sc("scenario: {duration_s: 0}").duration_s == 0.0  # type: ignore[attr-defined]  # open-ended (live)


def _one_line_error(path: Path) -> str:
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(path))
    text = str(exc.value)
    assert "\n" not in text
    with pytest.raises(ScenarioError) as exc2:  # the axle reader shares the document reader
        load_axle_scenario(str(path))
    assert str(exc2.value) == text
    return text


def test_files_that_are_not_scenarios_give_one_line(tmp_path: Path) -> None:
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(random.Random(1).randbytes(3000))
    assert "is not UTF-8 text" in _one_line_error(junk)  # was UnicodeDecodeError
    syntax = tmp_path / "syntax.yaml"
    syntax.write_text("scenario:\n  duration_s: 4\n  brake: {profile: {type: [ramp}\n", encoding="utf-8")
    assert "is not valid YAML: line 3" in _one_line_error(syntax)
    other = tmp_path / "other.yaml"
    other.write_text("scenario: {duration_s: 4}\nextra: 1\n", encoding="utf-8")
    assert "extra: unknown top-level key" in _one_line_error(other)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n", encoding="utf-8")
    assert "top-level 'scenario:' mapping" in _one_line_error(listing)


def test_every_shipped_scenario_passes_the_strict_reader() -> None:
    names = ["paper_100", "paper_25", "paper_2p5", "paper_session", "paper_spinup_no_wheel"]
    for name in names:
        assert 0.0 < load_scenario(name).duration_s <= MAX_DURATION_S
    for name in ("axle_imbalance", "axle_ovality_binding"):
        assert load_axle_scenario(name) is not None
