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
    ("[airframe]\nmass_kg = 0.0\n", ["airframe.mass_kg", "[0.001, 1000]"]),
    ("[airframe]\nmass_kg = -1.0\n", ["airframe.mass_kg", "[0.001, 1000]"]),
    ("[airframe]\nizz_kgm2 = 0\n", ["airframe.izz_kgm2", "[1e-07, 1000]"]),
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


def test_every_numeric_parameter_has_one_range_that_the_wire_uses():
    import dataclasses
    from vehicle.params import RANGES
    from wire import params as wire_params
    from wire.params import TABLE
    p = Params()
    numeric = {(s.name, f.name) for s in dataclasses.fields(p) for f in dataclasses.fields(getattr(p, s.name))
               if not isinstance(getattr(getattr(p, s.name), f.name), (bool, str))}
    assert numeric == set(RANGES)
    for spec in TABLE:
        if spec.kind in ("float", "int"):
            assert (spec.lo, spec.hi) == RANGES[(spec.section, spec.field)], spec.name
            for end in (spec.lo, spec.hi):   # what a file may hold, PARAM_SET may set back in float32
                assert wire_params.typed_value(spec, wire_params.as_param_set([end])[0]) is not None, (spec.name, end)


@pytest.mark.parametrize("text, words", [
    ("[airframe]\nmass_kg = 5000\n", ["airframe.mass_kg", "[0.001, 1000]", "5000"]),
    ("[initial]\npos_enu_m = [1e308, 0, 0]\n", ["initial.pos_enu_m", "[-1e+06, 1e+06]"]),
    ("[integration]\nh_s = 1e-9\n", ["integration.h_s", "[1e-05, 1]"]),
    ("[integration]\ndt_s = 1e6\n", ["integration.dt_s", "[0.0001, 1]"]),
    ("[integration]\ndt_s = 1.0\nh_s = 1e-5\n", ["100000 RK4 substeps", "at most 1000"]),
    ("[wind]\nseed = 16777217\n", ["wind.seed"]),
])
def test_files_refuse_what_the_wire_refuses(tmp_path, text, words):
    with pytest.raises(ParamError) as err:
        load_params(write(tmp_path, text))
    assert all(w in str(err.value) for w in words) and "\n" not in str(err.value)


def test_substeps_at_the_bound_are_taken():
    from vehicle.params import MAX_SUBSTEPS
    p = Params().replace("integration", dt_s=0.1, h_s=0.1 / MAX_SUBSTEPS)
    assert p.integration.substeps == MAX_SUBSTEPS


@pytest.mark.parametrize("content, words", [
    (bytes(range(256)), ["not UTF-8"]),
    ("[airframe]\nmass_kg = 0.5\n".encode("utf-16"), ["not UTF-8"]),
    (("a = " + "[" * 100_000 + "]" * 100_000).encode(), ["nested too deeply"]),
    (("a = " + "{b=" * 100_000 + "}" * 100_000).encode(), ["nested too deeply"]),
    (("[airframe]\nmass_kg = " + "[" * 300 + "]" * 300).encode(), ["airframe.mass_kg", "number"]),
    (b'[airframe]\n"a\\nb" = 1\n', ["unknown key", "'a\\nb'"]),
    (b"[initial]\npos_enu_m = [1, \"x\", 3]\n", ["initial.pos_enu_m[1]", "number"]),
    (b"x" * (2 << 20), ["larger than"]),
])
def test_bad_files_are_one_line_errors(tmp_path, content, words):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ParamError) as err:
        load_params(path)
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 400 and str(path) in msg
    assert all(w in msg for w in words), msg


def test_toml_dump_reads_back_to_the_same_parameters(tmp_path):
    from vehicle.params import params_to_toml
    p = (Params().replace("airframe", mass_kg=0.5123456789, frame="x").replace("battery", enabled=True, cells=6)
         .replace("initial", pos_enu_m=(1.25, -3.0, 2e5)).replace("air", model="air", profile="log"))
    path = tmp_path / "dump.toml"
    path.write_text(params_to_toml(p))
    assert load_params(path) == p
    path.write_text(params_to_toml(Params()))
    assert load_params(path) == load_params(PAPER_TOML)

