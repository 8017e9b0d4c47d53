"""The one build step of the wheel: three.js, from npm, copied in beside the pages.

three.js is pinned in package.json and installed by `npm ci` into node_modules/; it is
never committed and never fetched from a CDN. A wheel (or sdist-built install) gets a
copy under web/vendor/three/; an editable install serves node_modules/ directly
(server/routes/pages.py), so it needs no copy.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
THREE = ROOT / "node_modules" / "three"
THREE_FILES = ("build/three.module.js", "build/three.core.js", "LICENSE")
"""The ES module build (three.module.js imports three.core.js) and its licence."""


class BuildWithThree(build_py):
    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        missing = [f for f in THREE_FILES if not (THREE / f).is_file()]
        if missing:
            raise SystemExit(
                f"three.js is missing from node_modules/three ({', '.join(missing)}): "
                "run `npm ci` before building the wheel"
            )
        out = Path(self.build_lib) / "web" / "vendor" / "three"
        out.mkdir(parents=True, exist_ok=True)
        for f in THREE_FILES:
            shutil.copy2(THREE / f, out / Path(f).name)


setup(cmdclass={"build_py": BuildWithThree})
