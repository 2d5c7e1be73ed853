"""Parameter files: the shipped paper file, and every validation error naming the key and file."""
import pytest

from vehicle import PAPER_TOML, ParamError, Params, load_params


def write(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_paper_file_holds_the_defaults():
    assert load_params(PAPER_TOML) == Params()


def test_partial_file_keeps_other_defaults(tmp_path):
    p = load_params(write(tmp_path, "[airframe]\nmass_kg = 0.5\nframe = \"x\"\n[initial]\npos_enu_m = [1, 2, 3]\n"))
    assert p.airframe.mass_kg == 0.5 and p.airframe.frame == "x"
    assert p.initial.pos_enu_m == (1.0, 2.0, 3.0)
    assert p.airframe.ixx_kgm2 == Params().airframe.ixx_kgm2


@pytest.mark.parametrize("text, words", [
    ("[airframe]\nmas_kg = 0.5\n", ["unknown key", "airframe.mas_kg"]),
    ("[airfame]\nmass_kg = 0.5\n", ["unknown section", "airfame"]),
    ("[airframe]\nmass_kg = \"heavy\"\n", ["airframe.mass_kg", "number"]),
    ("[wind]\nenabled = 1\n", ["wind.enabled", "true or false"]),
    ("[wind]\nseed = 1.5\n", ["wind.seed", "integer"]),
    ("[airframe]\nmass_kg = nan\n", ["airframe.mass_kg", "finite"]),
    ("[airframe]\nixx_kgm2 = inf\n", ["airframe.ixx_kgm2", "finite"]),
    ("[airframe]\nmass_kg = 0.0\n", ["airframe.mass_kg", "> 0"]),
    ("[airframe]\nmass_kg = -1.0\n", ["airframe.mass_kg", "> 0"]),
    ("[airframe]\nizz_kgm2 = 0\n", ["airframe.izz_kgm2", "> 0"]),
    ("[airframe]\nvmin_v = 17.0\n", ["airframe.vmin_v", "vmax_v"]),
    ("[airframe]\nframe = \"hexa\"\n", ["airframe.frame"]),
    ("[integration]\nattitude = \"matrix\"\n", ["integration.attitude"]),
    ("[integration]\nh_s = 0\n", ["integration.h_s"]),
    ("[integration]\ndt_s = -0.01\n", ["integration.dt_s"]),
    ("[wind]\ngust_t0_s = 11.0\n", ["wind.gust_t0_s"]),
    ("[wind]\ntau_s = 0.0\n", ["wind.tau_s"]),
    ("[initial]\npos_enu_m = [1, 2]\n", ["initial.pos_enu_m", "3"]),
    ("[initial]\nrotor_radps = [0, 0, 0, 5000]\n", ["initial.rotor_radps"]),
    ("airframe = 3\n", ["[airframe]", "table"]),
    ("[airframe\nmass_kg = 1\n", ["not valid TOML"]),
])
def test_validation_errors_name_key_and_file(tmp_path, text, words):
    path = write(tmp_path, text)
    with pytest.raises(ParamError) as err:
        load_params(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg


def test_missing_file(tmp_path):
    with pytest.raises(ParamError, match="cannot read"):
        load_params(tmp_path / "nope.toml")


def test_replace_validates():
    with pytest.raises(ParamError, match="mass_kg"):
        Params().replace("airframe", mass_kg=float("nan"))
