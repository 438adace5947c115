"""The control-profile loader (schemas/profiles.py) on the packaged file and on temporary
ones: good files, unknown or out-of-bounds parameters, missing tables, the camera table,
and the elements (what differs between two profiles)."""

from __future__ import annotations

import pytest

from skyhold.schemas.params import load_params
from skyhold.schemas.profiles import (
    PROFILES,
    CameraSpec,
    ControlProfile,
    ProfileError,
    element_key,
    elements,
    load_profile,
    load_profiles,
    parse_profiles,
)

CAMERA = """
source = "profile"
mode = "2592x1944"
downscale = 1
focal_length_mm = 25.0
frame_rate_hz = 15.0
latency_s = 0.1
centroid_noise_px = 0.05
quantise = false
"""


def _file(paper_params: str = "", skyhold_params: str = "", skyhold_camera: str = CAMERA) -> str:
    return f"""
[paper]
description = "the paper's loops"
[paper.params]
{paper_params}
[paper.camera]
source = "preset"

[skyhold]
description = "skyhold's loops"
[skyhold.params]
{skyhold_params}
[skyhold.camera]
{skyhold_camera}
"""


def test_the_packaged_profiles_load_and_name_only_known_settable_params() -> None:
    profiles = load_profiles()
    assert set(PROFILES) <= set(profiles)
    table = load_params()
    for prof in profiles.values():
        for name, value in prof.params.items():
            assert table[name].check(value) is None, (prof.name, name)
    assert load_profile("paper").camera is None  # the preset's (paper's) camera
    sky = load_profile("skyhold").camera
    assert sky is not None
    assert sky.mode == "2592x1944" and sky.downscale == 1  # full resolution
    assert sky.quantise is False and sky.centroid_noise_px > 0.0  # sub-pixel, with noise
    assert 0.0 < sky.latency_s < 0.4  # below the core's target_max_age_ms default
    with pytest.raises(ProfileError, match="unknown profile 'fast'; choose one of paper"):
        load_profile("fast")


def test_firmware_params_are_the_defaults_with_the_profiles_values() -> None:
    """Whatever the packaged tables hold: each profile's values win, the rest are the
    params.toml defaults, so paper and skyhold differ exactly where their tables do."""
    table = load_params()
    paper, sky = load_profile("paper"), load_profile("skyhold")
    fp, fs = paper.firmware_params(), sky.firmware_params()
    for prof, fw in ((paper, fp), (sky, fs)):
        for name, spec in table.items():
            if spec.read_only:
                assert name not in fw
            else:
                assert fw[name] == prof.params.get(name, spec.default), (prof.name, name)
    differ = {n for n in fp if fp[n] != fs[n]}
    listed = {n for el in elements(paper, sky) for n in el.params}
    grouped = {n for ps in sky.groups.values() for n in ps}
    assert differ <= listed and listed - differ <= grouped  # equal only inside a group


def test_a_good_file_parses_params_and_camera() -> None:
    profiles = parse_profiles(
        _file("track_yaw_kp = 2.0\nsecant_comp = 0", "track_yaw_kp = 4.5\nduty_max = 0.9"),
        "t.toml",
    )
    assert profiles["paper"] == ControlProfile(
        "paper", "the paper's loops", {"track_yaw_kp": 2.0, "secant_comp": 0.0}, None
    )
    sky = profiles["skyhold"]
    assert sky.params == {"track_yaw_kp": 4.5, "duty_max": 0.9}
    assert sky.camera == CameraSpec("2592x1944", 1, 25.0, 15.0, 0.1, 0.05, False)


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ("no_such_gain = 1.0", r"t.toml: \[skyhold.params\] no_such_gain: unknown firmware"),
        ("duty_max = 1.5", r"\[skyhold.params\] duty_max = 1.5: outside \[0, 1\]"),
        ("rate_yaw_kp = -1", r"rate_yaw_kp = -1: outside"),
        ("secant_comp = 0.5", r"secant_comp = 0.5: not an integer"),
        ("loop_rate_hz = 500", r"loop_rate_hz = 500: read-only"),
        ('duty_max = "high"', r"duty_max: expected a number"),
    ],
)
def test_a_bad_parameter_is_one_line_naming_file_table_and_key(params: str, message: str) -> None:
    with pytest.raises(ProfileError, match=message) as exc:
        parse_profiles(_file(skyhold_params=params), "t.toml")
    assert "\n" not in str(exc.value)


def test_missing_tables_are_refused() -> None:
    text = _file()
    no_skyhold = text[: text.index("[skyhold]")]
    with pytest.raises(ProfileError, match=r"t.toml: missing table \[skyhold\]"):
        parse_profiles(no_skyhold, "t.toml")
    no_params = text.replace("[paper.params]\n", "")
    with pytest.raises(ProfileError, match=r"missing table \[paper.params\]"):
        parse_profiles(no_params, "t.toml")
    no_camera = text.replace('[paper.camera]\nsource = "preset"\n', "")
    with pytest.raises(ProfileError, match=r"\[paper.camera\]: missing table"):
        parse_profiles(no_camera, "t.toml")
    with pytest.raises(ProfileError, match="not valid TOML"):
        parse_profiles("[paper", "t.toml")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("quantise = false", ""), r"\[skyhold.camera\] quantise: missing key"),
        (('mode = "2592x1944"', 'mode = "4k"'), r"mode: '4k', choose one of 2592x1944"),
        (("latency_s = 0.1", "latency_s = -0.1"), r"latency_s: must be >= 0"),
        (("frame_rate_hz = 15.0", "frame_rate_hz = 0"), r"frame_rate_hz: must be > 0"),
        (("quantise = false", "quantise = 0"), r"quantise: expected bool"),
        (('source = "profile"', 'source = "mine"'), r"source: expected \"preset\" or"),
        (("downscale = 1", "downscale = 1\nzoom = 2"), r"unknown key\(s\) zoom"),
    ],
)
def test_a_bad_camera_table_is_refused(edit: tuple[str, str], message: str) -> None:
    with pytest.raises(ProfileError, match=message):
        parse_profiles(_file(skyhold_camera=CAMERA.replace(*edit)), "t.toml")


def test_elements_pair_yaw_and_pitch_params_and_skip_equal_values() -> None:
    assert element_key("track_yaw_ki") == element_key("track_pitch_ki") == "track_ki"
    assert element_key("fric_comp_yaw_duty") == "fric_comp_duty"
    assert element_key("ff_duty_per_rad_s_pitch") == "ff_duty_per_rad_s"
    assert element_key("gyro_aid") == "gyro_aid"
    profiles = parse_profiles(
        _file(
            "track_yaw_kp = 2.0\ntrack_pitch_kp = 2.0\nduty_max = 0.9",
            "track_yaw_kp = 4.0\ntrack_pitch_kp = 3.0\nduty_max = 0.9\nsecant_comp = 1",
        ),
        "t.toml",
    )
    els = elements(profiles["paper"], profiles["skyhold"])
    by = {e.name: e for e in els}
    assert list(by) == ["track_kp", "secant_comp", "camera"]  # params.toml order, camera last
    assert by["track_kp"].params == ("track_yaw_kp", "track_pitch_kp")
    assert by["track_kp"].off == {"track_yaw_kp": 2.0, "track_pitch_kp": 2.0}
    assert by["track_kp"].on == {"track_yaw_kp": 4.0, "track_pitch_kp": 3.0}
    assert by["secant_comp"].off == {"secant_comp": 0.0}  # paper: the default
    assert by["camera"].is_camera
    same = elements(profiles["paper"], profiles["paper"])
    assert same == []


def test_declared_element_groups_move_as_a_whole() -> None:
    """[skyhold.elements] groups parameters that only work together (e.g. gyro aiding and
    the tracking gains designed for it): one element, every member at the reference's
    value when left out, equal members included."""
    text = (
        _file(
            "track_yaw_kp = 2.0\ntrack_pitch_kp = 2.0",
            "track_yaw_kp = 4.0\ntrack_pitch_kp = 3.0\nsecant_comp = 1\nduty_max = 0.9",
        )
        + "[skyhold.elements]\n"
        + 'tracking = ["secant_comp", "track_yaw_kp", "track_pitch_kp", "track_yaw_wlag"]\n'
    )
    profiles = parse_profiles(text, "t.toml")
    sky = profiles["skyhold"]
    assert sky.groups == {
        "tracking": ("secant_comp", "track_yaw_kp", "track_pitch_kp", "track_yaw_wlag")
    }
    by = {e.name: e for e in elements(profiles["paper"], sky)}
    assert list(by) == ["tracking", "duty_max", "camera"]
    assert by["tracking"].params == (
        "track_yaw_kp",
        "track_yaw_wlag",
        "track_pitch_kp",
        "secant_comp",
    )
    wlag = load_params()["track_yaw_wlag"].default
    assert by["tracking"].off == {
        "track_yaw_kp": 2.0,
        "track_yaw_wlag": wlag,
        "track_pitch_kp": 2.0,
        "secant_comp": 0.0,
    }


@pytest.mark.parametrize(
    ("group", "message"),
    [
        ('a = ["nope"]', r"\[skyhold.elements\] a: nope: unknown firmware parameter"),
        ('a = ["duty_max"]\nb = ["duty_max"]', r"b: duty_max is already in a"),
        ('a = "duty_max"', r"a: expected a list of parameter names"),
        ('camera = ["duty_max"]', r"'camera' is the camera's element"),
    ],
)
def test_bad_element_groups_are_refused(group: str, message: str) -> None:
    with pytest.raises(ProfileError, match=message):
        parse_profiles(_file() + f"[skyhold.elements]\n{group}\n", "t.toml")
