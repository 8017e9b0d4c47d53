"""The wheel is the app: it ships the pages and migrations, and serves them installed.

Builds the wheel from this checkout, installs it into a fresh virtualenv (the heavy
dependencies come from the running environment through a .pth file placed after the
new venv's own site-packages, so the wheel's packages win over the editable install),
and runs `coachlab serve` from a directory outside the checkout.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.support.harness import free_port, serve_env, stop_process, wait_healthy

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "packaging-researcher-token-0123456789"
PIP = (sys.executable, "-m", "pip")
PACKAGES = ("coachlab", "core", "server", "web")
"""What the wheel installs ([tool.setuptools.packages.find] in pyproject.toml)."""

pytestmark = pytest.mark.slow


def _package_data() -> list[str]:
    """Every non-Python file the server needs at run time, as wheel member names."""
    web = [
        p
        for p in (ROOT / "web").rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    ]
    migrations = [
        p
        for p in (ROOT / "server" / "migrations").rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    ]
    return sorted(p.relative_to(ROOT).as_posix() for p in web + migrations)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # Built from a copy of the sources: no build/ left over in the checkout (a stale
    # build/lib would ship files deleted since), and no two builds sharing one.
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    # three.js as `npm ci` leaves it: setup.py copies it into the wheel.
    shutil.copytree(ROOT / "node_modules" / "three", src / "node_modules" / "three")
    for package in PACKAGES:
        shutil.copytree(ROOT / package, src / package, ignore=shutil.ignore_patterns("__pycache__"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [*PIP, "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", str(out), str(src)],
        check=True,
        cwd=out,
    )
    (built,) = out.glob("coachlab-*.whl")
    return built


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory, wheel: Path) -> Path:
    """A fresh virtualenv with the wheel installed; returns its bin/ directory."""
    root = tmp_path_factory.mktemp("venv")
    subprocess.run(
        [sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(root)],
        check=True,
    )
    py = root / "bin" / "python"
    subprocess.run(
        [*PIP, "--python", str(py), "install", "--quiet", "--no-deps", "--no-index", str(wheel)],
        check=True,
    )
    # Only now (pip above must not see the editable install): the running environment's
    # packages, after the new venv's own site-packages on sys.path.
    own = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (Path(own) / "zz_coachlab_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return root / "bin"


def _clean_env(tmp: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COACHLAB_", "PYTHON"))}
    return {**serve_env(tmp, TOKEN, base=env), "COACHLAB_CLIPS_DIR": str(tmp / "clips")}


def test_wheel_holds_the_pages_and_the_migration_template(wheel: Path) -> None:
    wanted = _package_data()
    assert "server/migrations/script.py.mako" in wanted
    assert any(name.startswith("web/js/") for name in wanted)
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"web/vendor/three/three.module.js", "web/vendor/three/three.core.js"} <= names
    assert [n for n in wanted if n not in names] == []
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == set(PACKAGES)


def test_installed_wheel_imports_from_its_venv(venv: Path, tmp_path: Path) -> None:
    code = "import coachlab, core, server, torch; print(server.__file__, coachlab.__file__)"
    out = subprocess.run(
        [str(venv / "python"), "-c", code],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=_clean_env(tmp_path),
    ).stdout.split()
    for path in out:
        assert Path(path).resolve().is_relative_to(venv.parent.resolve()), path


def test_installed_bench_says_it_needs_a_checkout(venv: Path, tmp_path: Path) -> None:
    r = subprocess.run(
        [str(venv / "coachlab"), "bench", "sim", "--out", "x.json"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=_clean_env(tmp_path),
    )
    assert r.returncode == 2
    assert "bench/ not found next to core/" in r.stderr


@pytest.fixture
def served(venv: Path, tmp_path: Path) -> Iterator[str]:
    work = tmp_path / "work"
    work.mkdir()
    port = free_port()
    where = ("--host", "127.0.0.1", "--port", str(port))
    log = tmp_path / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [str(venv / "coachlab"), "serve", "--no-workers", "--no-pretrain", *where],
            cwd=work,
            env=_clean_env(tmp_path),
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(url, proc, log, timeout_s=60.0)
        yield url
    finally:
        stop_process(proc)


def test_installed_server_serves_the_pages(served: str) -> None:
    with httpx.Client(base_url=served, timeout=10.0) as c:
        studies = c.get("/api/v1/studies", headers={"Authorization": f"Bearer {TOKEN}"})
        assert studies.status_code == 200, studies.text
        study = studies.json()["data"][0]["id"]  # a demo study the server made
        pages = {}
        for path in ("/", f"/join/{study}", "/dashboard"):
            r = c.get(path)
            assert r.status_code == 200, path
            assert r.headers["content-type"].startswith("text/html"), path
            pages[path] = r.text
        scripts = re.findall(r'<script[^>]*src="(/static/[^"]+\.js)"', pages[f"/join/{study}"])
        assert scripts
        for src in scripts:
            r = c.get(src)
            assert r.status_code == 200, src
            assert "javascript" in r.headers["content-type"], src
        # three.js from the wheel's own copy (this server runs outside the checkout).
        r = c.get("/static/vendor/three/three.module.js")
        assert r.status_code == 200
        assert "javascript" in r.headers["content-type"]
