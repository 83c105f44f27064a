"""Where the package finds its model and scenario files.

In a source checkout the files at the top of the repository (``models/``, ``scenarios/``) are
used; an installed wheel carries copies in ``tiltbot_mj/_data/`` (see ``setup.py``).
"""

import pathlib

_PKG = pathlib.Path(__file__).resolve().parents[1]  # the tiltbot_mj package
_REPO = _PKG.parent


def data_dir(folder: str) -> pathlib.Path:
    """Directory ``models`` or ``scenarios``: the repository's if present, else the shipped copy."""
    repo = _REPO / folder
    if repo.is_dir() and (_REPO / "pyproject.toml").is_file():
        return repo
    return _PKG / "_data" / folder


def default_model_path() -> pathlib.Path:
    """Path of ``tiltbot.xml``."""
    return data_dir("models") / "tiltbot.xml"


def scenarios_dir() -> pathlib.Path:
    """Directory of the scenario TOML files."""
    return data_dir("scenarios")
