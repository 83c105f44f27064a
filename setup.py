"""Build hook: ship ``models/`` and ``scenarios/`` inside the package.

``models/tiltbot.xml`` and ``scenarios/*.toml`` at the top of the repository stay the source;
building a wheel copies them to ``tiltbot_mj/_data/`` so that a non-editable install finds them.
"""

import pathlib
import shutil

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = pathlib.Path(__file__).resolve().parent


class BuildPyWithData(build_py):
    def run(self):
        super().run()
        for folder, pattern in (("models", "*.xml"), ("scenarios", "*.toml")):
            dst = pathlib.Path(self.build_lib) / "tiltbot_mj" / "_data" / folder
            dst.mkdir(parents=True, exist_ok=True)
            for src in sorted((ROOT / folder).glob(pattern)):
                shutil.copy2(src, dst / src.name)


setup(cmdclass={"build_py": BuildPyWithData})
