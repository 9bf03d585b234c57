"""Printer profiles: the shipped ones load, bad ones are refused with one line naming the field."""

import pytest

from amorsyn.applications.printing.profiles import load_profile, shipped_profiles


def test_the_shipped_profiles_load():
    names = shipped_profiles()
    assert {"generic-marlin", "cutter-mcode-axis", "servo-cut-e"} <= set(names)
    for name in names:
        profile = load_profile(name)
        assert profile.name == name and profile.description
        assert profile.min_fiber_length >= profile.cutter_offset
    assert load_profile("cutter-mcode-axis").feed_axis == "A"
    assert load_profile("servo-cut-e").feed_ratio == pytest.approx(0.95)


def test_a_profile_file_and_inch_units(tmp_path):
    text = (load_profile.__globals__["PROFILE_DIR"] / "generic-marlin.toml").read_text()
    path = tmp_path / "mine.toml"
    text = text.replace('units = "mm"', 'units = "in"').replace("bed = [220.0, 220.0]", "bed = [10, 8]")
    path.write_text(text.replace("travel_speed = 3000.0", "travel_speed = 120.0"))
    profile = load_profile(path)
    assert profile.name == "mine" and profile.bed_mm == pytest.approx((254.0, 203.2))


@pytest.mark.parametrize(
    "change, message",
    [
        (("feed_ratio = 1.0", "feed_ratio = -1.0"), "feed_ratio must be > 0"),
        (('feed_axis = "E"', 'feed_axis = "X"'), "feed_axis"),
        (("cutter_offset = 0.0", "cutter_offset = 50.0"), "shorter than cutter_offset"),
        (("print_speed = 360.0", 'print_speed = "fast"'), "print_speed must be a finite number"),
        (('units = "mm"', 'units = "furlong"'), "units must be mm or in"),
        (('units = "mm"', 'unit = "mm"'), "unknown field 'unit'"),
        (("bed = [220.0, 220.0]", "bed = [220.0]"), "bed must be"),
        (("travel_height = 5.0", "travel_height = 0.1"), "below print_height"),
        (('units = "mm"', "units = "), "cannot read printer profile"),
        (("print_speed = 360.0", "print_speed = 1e300"), "print_speed 1e\\+300 mm/min is outside 1..60000 mm/min"),
        (("travel_height = 5.0", "travel_height = 5e9"), "travel_height .* is outside"),
        (("bed = [220.0, 220.0]", "bed = [220.0, 1e12]"), "bed .* is outside"),
        (("feed_ratio = 1.0", "feed_ratio = 1e9"), "feed_ratio must be in"),
        (("nozzle_temperature = 210.0", "nozzle_temperature = 2100.0"), "nozzle_temperature must be in 0..500"),
        (("nozzle_temperature = 210.0", "nozzle_temperature = 0.0"), "refuse E moves below 170"),
        (('firmware = "marlin"', 'firmware = "reprap"'), "firmware must be one of"),
        (("requires = [", "requires = [1, "), "requires must be a list of text"),
    ],
)
def test_bad_profiles_name_the_field(tmp_path, change, message):
    text = (load_profile.__globals__["PROFILE_DIR"] / "generic-marlin.toml").read_text()
    assert change[0] in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(change[0], change[1]))
    with pytest.raises(ValueError, match=message) as info:
        load_profile(path)
    assert "\n" not in str(info.value)


def test_unknown_profile_lists_the_shipped_ones(tmp_path):
    with pytest.raises(ValueError, match="unknown printer profile 'prusa'.*generic-marlin"):
        load_profile("prusa")
    with pytest.raises(ValueError, match="does not exist"):
        load_profile(tmp_path / "none.toml")


def test_cold_extrusion_allowed_by_m302_lets_an_unheated_e_profile_load(tmp_path):
    text = (load_profile.__globals__["PROFILE_DIR"] / "generic-marlin.toml").read_text()
    text = text.replace("nozzle_temperature = 210.0", "nozzle_temperature = 0.0")
    path = tmp_path / "cold.toml"
    path.write_text(text.replace("G28 ; home all axes", "G28 ; home all axes\nM302 P1 ; allow cold E moves"))
    assert load_profile(path).nozzle_temperature == 0


def test_every_shipped_profile_declares_heat_firmware_and_what_it_relies_on():
    for name in shipped_profiles():
        profile = load_profile(name)
        assert profile.firmware in ("marlin", "klipper") and profile.requires
        assert profile.nozzle_temperature >= 170 and profile.bed_temperature > 0
    klipper = load_profile("klipper-cut")
    assert klipper.cut_gcode == "CUT" and "[gcode_macro CUT]" in klipper.macros
    assert "M810 M3" in load_profile("cutter-mcode-axis").start_gcode  # the macro the cut calls is defined
