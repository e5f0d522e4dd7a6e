"""The upslab command line: through a real subprocess (and serve's set-up, in-process)."""

import json
import subprocess
import sys

import pytest


def upslab(*args):
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True,
                          timeout=120)


def test_solve_json_contract():
    out = upslab("solve", "--d1", "0.314", "--d2", "0.242", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) == {"geometry", "d", "status", "real_count", "solutions", "polynomial", "self_motion"}
    assert data["geometry"]["a2"] == [0.1, -0.1, 0.03]
    assert data["d"] == [0.314, 0.242] and data["status"] == "regular" and data["real_count"] == 4
    assert len(data["solutions"]) == 8 and data["self_motion"] is None
    first = data["solutions"][0]
    assert {"alpha", "beta", "real", "multiplicity", "residual"} <= set(first)
    assert len(first["alpha"]) == 2 and first["multiplicity"] == 1
    assert data["polynomial"]["variable"] == "t_alpha" and len(data["polynomial"]["coefficients"]) == 9


def test_solve_table_is_readable():
    out = upslab("solve", "--d1", "0.314", "--d2", "0.242")
    assert out.returncode == 0
    assert "regular: 4 real solutions" in out.stdout
    assert len(out.stdout.strip().splitlines()) == 10


def test_self_motion_json():
    out = upslab("solve", "--geometry", "paper-aligned-0", "--d1", "0.24041630560342614",
                 "--d2", "0.32449961479175904", "--json")
    data = json.loads(out.stdout)
    assert data["status"] == "self-motion" and len(data["solutions"]) == 2
    assert data["self_motion"]["description"] == "beta = -pi/2, alpha free"
    assert len(data["self_motion"]["curves"][0]) > 100


def test_geometry_from_inline_json_and_file(tmp_path):
    geometry = {"r": 0.3, "a1": [0.1, 0.1, 0], "a2": [0.1, -0.1, 0.03], "b1": [0.03, 0.03, 0],
                "b2": [0.03, -0.03, 0]}
    inline = upslab("solve", "--geometry", json.dumps(geometry), "--d1", "0.314", "--d2", "0.242", "--json")
    path = tmp_path / "g.json"
    path.write_text(json.dumps(geometry))
    from_file = upslab("solve", "--geometry", str(path), "--d1", "0.314", "--d2", "0.242", "--json")
    assert json.loads(inline.stdout)["real_count"] == json.loads(from_file.stdout)["real_count"] == 4


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--d1", "nan", "--d2", "0.2"], "--d1"),
        (["--d1", "inf", "--d2", "0.2"], "--d1"),
        (["--d1", "-0.3", "--d2", "0.2"], "d1"),
        (["--d1", "0.3", "--d2", "0"], "d2"),
        (["--d1", "abc", "--d2", "0.2"], "--d1"),
        (["--geometry", "nope", "--d1", "0.3", "--d2", "0.2"], "unknown preset"),
        (["--geometry", '{"r": 0', "--d1", "0.3", "--d2", "0.2"], "malformed JSON"),
        (["--geometry", '{"r": 0, "a1": [0,0,0], "a2": [1,0,0], "b1": [0,0,0], "b2": [0,0,0]}',
          "--d1", "0.3", "--d2", "0.2"], "r: must be > 0"),
        (["--geometry", '{"r": 0.3, "a1": [0,0,-1], "a2": [1,0,0], "b1": [0,0,0]}',
          "--d1", "0.3", "--d2", "0.2"], "b2: is required"),
        (["--geometry", '{"r": NaN, "a1": [0,0,0], "a2": [1,0,0], "b1": [0,0,0], "b2": [0,0,0]}',
          "--d1", "0.3", "--d2", "0.2"], "malformed JSON"),
        (["--geometry", "missing.json", "--d1", "0.3", "--d2", "0.2"], "cannot read"),
        (["--d2", "0.2"], "--d1"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, needle):
    out = upslab("solve", *args)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert needle in lines[0]
    assert out.stdout == ""


def test_serve_sets_the_gil_switch_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    # The server's threads hand the workers their frames sooner with a short switch interval
    # (app/settings.py); serve applies the setting before uvicorn runs.
    import sys

    from app import server

    seen: list[float] = []

    def run(self: server._Server) -> None:
        seen.append(sys.getswitchinterval())
        self.started = True

    previous = sys.getswitchinterval()
    monkeypatch.setattr(server._Server, "run", run)
    monkeypatch.setattr("logging.config.dictConfig", lambda config: None)  # the test run's logging stays
    monkeypatch.setenv("UPSLAB_GIL_SWITCH_SECONDS", "0.002")
    try:
        server.serve(port=0)
    finally:
        sys.setswitchinterval(previous)
    assert seen == [0.002]
