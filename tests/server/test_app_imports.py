"""The API process stays light: importing the app loads no torch (workers load models)."""

from __future__ import annotations

import subprocess
import sys


def test_importing_the_app_loads_no_torch() -> None:
    code = "import sys, server.app; print('torch' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "False", out.stderr
