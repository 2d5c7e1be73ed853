"""python -m gcs_scripts identify: usage errors, a bad log, and a short round trip through SITLs
(fly a vehicle off the paper's, fit its log, replay the same commands on the identified one)."""
import re
import subprocess
import sys

import pytest

from gcs_scripts.__main__ import main
from support.sitl import running_sitl
from vehicle import Params, load_params


def test_usage_errors_exit_2(capsys, tmp_path):
    for argv in (["identify"], ["identify", "fit", "x.tlog", "--arm-length", "0.2", "--out", "p.toml"],
                 ["identify", "fit", "x.tlog", "--mass", "-1", "--arm-length", "0.2", "--out", "p.toml"],
                 ["identify", "fly", "--out", str(tmp_path), "--params", str(tmp_path / "none.toml")],
                 ["identify", "fly", "--out", str(tmp_path), "--connect", "udpin:1.2.3.4:5"]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2, argv
    assert "error" in capsys.readouterr().err


def test_unreadable_and_empty_logs_exit_2(capsys, tmp_path):
    assert main(["identify", "fit", str(tmp_path / "none.tlog"), "--mass", "0.5", "--arm-length", "0.2",
                 "--out", str(tmp_path / "p.toml")]) == 2
    (tmp_path / "empty.tlog").write_bytes(b"")
    assert main(["identify", "fit", str(tmp_path / "empty.tlog"), "--mass", "0.5", "--arm-length", "0.2",
                 "--out", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "no lock-step bundle" in err and not (tmp_path / "p.toml").exists()


def test_round_trip_through_the_sitl(tmp_path):
    a = Params().airframe
    truth = tmp_path / "truth.toml"
    truth.write_text(f"[airframe]\nmass_kg = 0.6\nizz_kgm2 = {1.2 * a.izz_kgm2!r}\n"
                     f"motor_bm_radps2_per_v = {0.9 * a.motor_bm_radps2_per_v!r}\n")
    run = lambda *argv: subprocess.run([sys.executable, "-m", "gcs_scripts", "identify", *argv], capture_output=True,
                                       text=True, timeout=120)
    fly = run("fly", "--out", str(tmp_path), "--params", str(truth), "--seconds", "10")
    assert fly.returncode == 0, fly.stderr
    tlog = tmp_path / "excitation.tlog"
    got = run("fit", str(tlog), "--mass", "0.6", "--arm-length", "0.225", "--out", str(tmp_path / "id.toml"))
    assert got.returncode == 0, got.stderr
    ident = load_params(tmp_path / "id.toml").airframe
    assert abs(ident.izz_kgm2 / (1.2 * a.izz_kgm2) - 1) < 1e-4
    assert abs(ident.motor_bm_radps2_per_v / (0.9 * a.motor_bm_radps2_per_v) - 1) < 1e-5
    rep = run("replay", str(tlog), "--params", str(tmp_path / "id.toml"))
    assert rep.returncode == 0, rep.stderr
    frames, max_2s_m = re.match(r"identify replay: (\d+) frames of .* (\S+) m over 2 s,", rep.stdout).groups()
    assert int(frames) == 1000 and float(max_2s_m) < 1e-6


def test_fly_on_a_shared_sitl_restores_its_parameters_or_says_it_keeps_them(tmp_path):
    with running_sitl("--param", "INIT_Z=0.5") as sitl:
        address = f"udpout:127.0.0.1:{sitl.port}"
        run = lambda *argv: subprocess.run([sys.executable, "-m", "gcs_scripts", "identify", "fly", "--out",
                                            str(tmp_path), "--seconds", "0.2", "--connect", address, *argv],
                                           capture_output=True, text=True, timeout=120)
        restored = run()
        assert restored.returncode == 0, restored.stderr
        assert "restored the parameters this run changed" in restored.stderr and "INIT_Z=0.5" in restored.stderr
        assert "INIT_W1=0.0" in restored.stderr
        kept = run("--keep-params")
        assert kept.returncode == 0, kept.stderr
        assert "kept the parameters this run changed" in kept.stderr and "INIT_Z 0.5 -> 2.0" in kept.stderr
