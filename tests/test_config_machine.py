"""Machine profiles and the strict TOML loader."""

import pytest

from hybridfab.errors import UserError
from hybridfab.machine import load_machine, shipped_profiles


def test_shipped_profiles_load():
    assert {"desktop", "hybrid-gantry"} <= set(shipped_profiles())
    d = load_machine("desktop")
    assert (d.bed.x_mm, d.bed.y_mm, d.bed.z_mm) == (250, 210, 210)
    assert d.motion.max_feed_mm_s.x == 500 and d.motion.max_accel_mm_s2.z == 500
    assert d.gantry_clearance_mm == 20
    g = load_machine("hybrid-gantry")
    assert (g.bed.x_mm, g.bed.y_mm, g.bed.z_mm) == (1500, 1800, 360)
    assert g.subtractive.tool_offset_mm == (0, 100, 120)
    assert [b.name for b in g.head.boxes] == ["heater_block", "carriage", "gantry"]


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return p


BASE = """
[bed]
x_mm = 200
y_mm = 200
z_mm = 200
[motion]
max_feed_mm_s = { x = 100, y = 100, z = 10, e = 50 }
max_accel_mm_s2 = { x = 1000, y = 1000, z = 100, e = 1000 }
"""


def test_minimal_profile(tmp_path):
    m = load_machine(_write(tmp_path, BASE))
    assert m.name == "m" and m.limits[0] == (0, 200)


@pytest.mark.parametrize("extra,msg", [
    ("[cooling]\nmin_layer_tme_s = 3\n", "did you mean 'min_layer_time_s'"),
    ("[extrusion]\nnozzle_diameter_mm = 'big'\n", "must be a number"),
    ("[gcode]\nflavor = 'smoothie'\n", "must be one of"),
    ("[[head.boxes]]\nname='x'\nz_min_mm=-1\n", "below the nozzle tip"),
])
def test_profile_errors(tmp_path, extra, msg):
    with pytest.raises(UserError, match=msg):
        load_machine(_write(tmp_path, BASE + extra))


def test_missing_and_broken(tmp_path):
    with pytest.raises(UserError, match="missing key 'bed'"):
        load_machine(_write(tmp_path, "[motion]\n"))
    with pytest.raises(UserError, match="invalid TOML"):
        load_machine(_write(tmp_path, "[bed\n"))
    with pytest.raises(UserError, match="unknown machine 'laser'"):
        load_machine("laser")
