"""One version: pyproject.toml's, which ``endodepth.__version__`` and CITATION.cff give."""

import subprocess
import sys
import tomllib

import yaml
from workflow_runner import REPOSITORY

import endodepth

VERSION = tomllib.loads((REPOSITORY / "pyproject.toml").read_text())["project"]["version"]


def test_the_package_and_the_citation_give_the_projects_version():
    assert endodepth.__version__ == VERSION
    citation = yaml.safe_load((REPOSITORY / "CITATION.cff").read_text())
    assert citation["version"] == VERSION
    paper = citation["references"][0]
    assert paper["doi"] == "10.1109/TMI.2019.2950936"


def test_the_version_of_a_source_tree_not_installed(tmp_path):
    """As the workflow's conda env imports it (src/ on the path, no package metadata)."""
    (tmp_path / "src/endodepth").mkdir(parents=True)
    init = REPOSITORY / "src/endodepth/__init__.py"
    (tmp_path / "src/endodepth/__init__.py").write_text(init.read_text())
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "endodepth"\nversion = "9.8.7"\n')
    code = f"import sys; sys.path.insert(0, {str(tmp_path / 'src')!r}); import endodepth; "
    code += "print(endodepth.__version__)"
    result = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["9.8.7"]
