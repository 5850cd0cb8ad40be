"""Packaging checks: package.xml, setup.py, requirement pins, a ROS-free core."""

from __future__ import annotations

import re
import runpy
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEP_TAGS = ("depend", "exec_depend", "build_depend", "build_export_depend")


def _package_xml() -> ET.Element:
    return ET.parse(ROOT / "package.xml").getroot()


def _init_version() -> str:
    text = (ROOT / "hetuav_ros" / "__init__.py").read_text(encoding="utf-8")
    match = re.search(r"""^__version__\s*=\s*["']([^"']+)["']""", text, re.MULTILINE)
    assert match, "hetuav_ros/__init__.py has no __version__"
    return match.group(1)


@pytest.fixture(scope="module")
def setup_kwargs(monkeypatch_module) -> dict:
    """The keyword arguments setup.py passes to setuptools.setup (nothing is built)."""
    import setuptools

    captured: dict = {}
    monkeypatch_module.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
    monkeypatch_module.chdir(ROOT)
    runpy.run_path(str(ROOT / "setup.py"), run_name="__main__")
    assert captured, "setup.py did not call setuptools.setup"
    return captured


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_package_xml_format3_and_ros_deps():
    root = _package_xml()
    assert root.tag == "package"
    assert root.get("format") == "3"
    assert root.findtext("name") == "hetuav_ros"
    assert root.findtext("license") == "Apache-2.0"
    deps = {el.text.strip() for tag in DEP_TAGS for el in root.iter(tag) if el.text}
    assert {"rclpy", "std_msgs"} <= deps, deps
    assert root.findtext("export/build_type") == "ament_python"
    assert root.find("maintainer") is not None and root.find("description") is not None


def test_versions_agree(setup_kwargs):
    import hetuav_ros

    assert setup_kwargs["version"] == hetuav_ros.__version__ == _init_version()
    assert _package_xml().findtext("version") == hetuav_ros.__version__


def test_setup_ament_layout(setup_kwargs):
    assert setup_kwargs["name"] == "hetuav_ros"
    data_files = dict(setup_kwargs["data_files"])
    assert data_files["share/ament_index/resource_index/packages"] == ["resource/hetuav_ros"]
    assert data_files["share/hetuav_ros"] == ["package.xml"]
    for files in data_files.values():
        for f in files:
            assert (ROOT / f).is_file(), f
    assert "hetuav = hetuav_ros.cli:main" in setup_kwargs["entry_points"]["console_scripts"]
    packages = setup_kwargs["packages"]
    assert "hetuav_ros" in packages
    assert not any(p == "tests" or p.startswith("tests.") for p in packages)
    cfg = (ROOT / "setup.cfg").read_text(encoding="utf-8")
    assert "script_dir=$base/lib/hetuav_ros" in cfg
    assert "install_scripts=$base/lib/hetuav_ros" in cfg


def test_every_code_folder_is_a_package(setup_kwargs):
    """A folder of modules without __init__.py is dropped by find_packages: a non-editable
    install (colcon build, pip install .) would then lack it."""
    packages = set(setup_kwargs["packages"])
    missing = sorted(
        ".".join(d.relative_to(ROOT).parts)
        for d in (ROOT / "hetuav_ros").rglob("*")
        if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
        and ".".join(d.relative_to(ROOT).parts) not in packages
    )
    assert not missing, f"folders with modules but no __init__.py: {missing}"


def test_core_requirements_pinned():
    def names(path: Path) -> dict[str, str]:
        out = {}
        for line in path.read_text(encoding="utf-8").splitlines():
            line = line.split("#", 1)[0].strip()
            if line:
                name = re.split(r"[<>=!~\[; ]", line, maxsplit=1)[0]
                out[re.sub(r"[-_.]+", "-", name).lower()] = line
        return out

    direct = names(ROOT / "requirements" / "core.in")
    pinned = names(ROOT / "requirements" / "core.txt")
    assert direct.keys() <= pinned.keys(), direct.keys() - pinned.keys()
    loose = [line for line in pinned.values() if not re.fullmatch(r"[A-Za-z0-9_.\-]+==[^=\s]+", line)]
    assert not loose, f"not exact pins: {loose}"
    for heavy in ("torch", "rclpy", "ortools"):
        assert heavy not in pinned, f"{heavy} belongs in its own requirements file"


def test_pytest_config_markers():
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "project" not in cfg, "setup.py is the build entry: no [project] table"
    ini = cfg["tool"]["pytest"]["ini_options"]
    assert ini["testpaths"] == ["tests"]
    markers = " ".join(ini["markers"])
    assert "slow:" in markers and "ros:" in markers


def test_core_imports_without_ros_torch_zenoh():
    code = (
        "import hetuav_ros.core.model, sys; "
        "bad = [m for m in ('rclpy', 'torch', 'zenoh') if m in sys.modules]; "
        "assert not bad, bad"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
