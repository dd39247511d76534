"""Self-supervised dense depth estimation for monocular endoscopy (Liu et al., IEEE TMI 2019)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("endodepth")
except PackageNotFoundError:
    # Not installed: imported from the repository's src/ (the workflow's conda env), whose
    # pyproject.toml holds the version.
    import tomllib
    from pathlib import Path

    _pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    __version__ = tomllib.loads(_pyproject.read_text())["project"]["version"]
