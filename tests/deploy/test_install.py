"""What the Dockerfile does, in a fresh virtualenv (no Docker engine runs here).

The build context is copied exactly as the Dockerfile's COPY lines say, the wheel is built and
installed with the Dockerfile's own RUN command, and the server is started with its CMD and
checked with its HEALTHCHECK, from a folder outside the repository: the installed package (not
the source tree) must serve the page, plotly.js and /healthz, and exit 0 on SIGTERM.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.deploy.conftest import ROOT
from tests.harness import free_port, wait_http

pytestmark = pytest.mark.deploy

DOCKERFILE = ROOT / "Dockerfile"


def _instructions() -> list[tuple[str, str]]:
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_the_dockerfile_install_works_in_a_fresh_virtualenv(tmp_path: Path) -> None:
    steps = _instructions()
    build, wheels, home = tmp_path / "build", tmp_path / "wheels", tmp_path / "home"
    build.mkdir()
    home.mkdir()
    # COPY src... dest, relative to WORKDIR /build: the same files, nothing else.
    for word, rest in steps:
        if word == "COPY":
            *sources, dest = rest.split()
            target = build / dest.removeprefix("./")
            for source in sources:
                path = ROOT / source
                if path.is_dir():
                    shutil.copytree(path, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
                else:
                    target.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(path, target / path.name)
    runs = [rest for word, rest in steps if word == "RUN" and "pip wheel" in rest]
    assert len(runs) == 1, "the Dockerfile should build and install the wheel in one RUN"
    run = runs[0]
    assert "pip wheel --no-deps -w /wheels ." in run and "pip install /wheels/*.whl" in run, run

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    bin_ = venv / "bin"
    env = {**{k: v for k, v in os.environ.items() if not k.startswith(("UPSLAB_", "VIRTUAL_ENV"))},
           "PATH": f"{bin_}{os.pathsep}{os.environ.get('PATH', '')}", "PIP_DISABLE_PIP_VERSION_CHECK": "1",
           "PYTHONDONTWRITEBYTECODE": "1"}
    # The Dockerfile's RUN, with its absolute paths moved into the temporary folder.
    command = run.split(" && rm -rf ", 1)[0].replace("/wheels", str(wheels))
    assert "/build" not in command and " rm " not in command, command
    started = time.monotonic()
    done = subprocess.run(["sh", "-c", command], cwd=build, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    install_seconds = time.monotonic() - started
    [wheel] = wheels.glob("upslab-*.whl")
    size = wheel.stat().st_size / 1e3
    print(f"wheel {wheel.name}: {size:.0f} kB, built+installed in {install_seconds:.0f} s")

    # The installed package, not the repository: no source tree near the server's cwd.
    probe = "import app.main, kinematics; print(app.main.__file__, kinematics.__file__)"
    where = subprocess.run([str(bin_ / "python"), "-c", probe],
                           cwd=home, env=env, capture_output=True, text=True, check=True).stdout
    assert str(venv) in where and str(ROOT) not in where, where

    # The CMD, with the image's environment (loopback here instead of 0.0.0.0).
    [cmd] = [rest for word, rest in steps if word == "CMD"]
    argv = json.loads(cmd)  # exec form: a JSON array
    port = free_port()
    server_env = {**env, "UPSLAB_HOST": "127.0.0.1", "UPSLAB_PORT": str(port), "HOME": str(home),
                  "UPSLAB_INSTANCE_ID": "installed"}
    log = tmp_path / "server.log"
    with log.open("wb") as out:
        server = subprocess.Popen(argv, cwd=home, env=server_env, stdout=out, stderr=subprocess.STDOUT)
    try:
        base = f"http://127.0.0.1:{port}"
        wait_http(base + "/healthz", server, logs=(log,))
        page = httpx.get(base + "/", trust_env=False)
        assert page.status_code == 200
        for panel in range(1, 9):
            assert f'data-testid="panel-p{panel}"' in page.text
        plotly_src = re.search(r'<script src="\./(vendor/plotly-[^"]+)"', page.text)
        assert plotly_src, "the page loads plotly.js from the app"
        plotly = httpx.get(f"{base}/{plotly_src.group(1)}", trust_env=False)
        assert plotly.status_code == 200 and len(plotly.content) > 1_000_000
        assert httpx.get(base + "/static/js/main.js", trust_env=False).status_code == 200
        health = httpx.get(base + "/healthz", trust_env=False).json()
        assert health["status"] == "ok" and health["instance"] == "installed"
        # The HEALTHCHECK command itself.
        [check] = [rest for word, rest in steps if word == "HEALTHCHECK"]
        probe = shlex.split(check.split(" CMD ", 1)[1])
        probe[0] = str(bin_ / "python")
        assert subprocess.run(probe, env=server_env, timeout=10).returncode == 0
        # docker stop: SIGTERM, then a clean exit well before Docker's 10 s SIGKILL.
        stopping = time.monotonic()
        server.send_signal(signal.SIGTERM)
        code = server.wait(timeout=10)
        took = time.monotonic() - stopping
        print(f"SIGTERM -> exit {code} in {took:.2f} s")
        assert code == 0, log.read_text()[-3000:]
        assert took < 8
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(timeout=10)
