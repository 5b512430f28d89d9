"""End to end: ``python -m icesim`` as a subprocess."""

import subprocess
import sys

import numpy as np

from icesim import read_survey, read_truth


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "icesim", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_cli_writes_survey_and_truth(tmp_path):
    out = tmp_path / "s.nc"
    res = _run("--scenario", "small", "--seed", "1", "--set", "multibeam.n_beams=8", "--out", str(out))
    assert res.returncode == 0, res.stderr
    line = res.stdout.strip()
    for word in ("duration", "distance", "DVL", "pings", "valid beams", "rotation", "deg", "drift"):
        assert word in line
    survey = read_survey(out)
    truth = read_truth(tmp_path / "s.truth.nc")
    assert survey.multibeam.range_m.shape[1] == 8
    assert f"DVL {survey.dvl.t_s.size} pings" in line
    assert truth.attrs["seed"] == 1 and np.isfinite(truth.mesh_vertices_b_m).all()


def test_cli_scenario_file_round_trip(tmp_path):
    toml = tmp_path / "my.toml"
    res = _run("--scenario", "small", "--set", "vehicle.speed_m_s=2", "--write-scenario", str(toml))
    assert res.returncode == 0, res.stderr
    assert "speed_m_s = 2.0" in toml.read_text()
    res = _run("--scenario", str(toml), "--noise-free", "--set", "multibeam.enabled=false",
               "--out", str(tmp_path / "f.nc"))
    assert res.returncode == 0, res.stderr
    assert "multibeam off" in res.stdout
    survey = read_survey(tmp_path / "f.nc")
    assert survey.multibeam is None
    np.testing.assert_array_equal(survey.nav.pos_ned_m, survey.nav.pos_raw_ned_m)


def test_cli_list_and_errors(tmp_path):
    res = _run("--list-scenarios")
    assert res.returncode == 0 and "paper" in res.stdout and "small" in res.stdout
    res = _run("--scenario", "small", "--set", "vehicle.speed_m_s=-1", "--out", str(tmp_path / "x.nc"))
    assert res.returncode == 2
    assert "vehicle.speed_m_s" in res.stderr and "-1" in res.stderr
    assert "Traceback" not in res.stderr
    res = _run("--scenario", "no-such-preset")
    assert res.returncode == 2 and "no-such-preset" in res.stderr and "Traceback" not in res.stderr
    res = _run("--help")
    assert res.returncode == 0 and "--set" in res.stdout and "--noise-free" in res.stdout
