"""Build entry for hetuav_ros (setuptools; also what colcon's ament_python calls).

The version lives in one place, ``hetuav_ros/__init__.py``; package.xml must match it
(tests/test_packaging.py checks both).
"""

import re
from pathlib import Path

from setuptools import find_namespace_packages, setup

PACKAGE_NAME = "hetuav_ros"
HERE = Path(__file__).resolve().parent


def read_version() -> str:
    text = (HERE / PACKAGE_NAME / "__init__.py").read_text(encoding="utf-8")
    match = re.search(r"""^__version__\s*=\s*["']([^"']+)["']""", text, re.MULTILINE)
    if match is None:
        raise RuntimeError(f"no __version__ in {PACKAGE_NAME}/__init__.py")
    return match.group(1)


setup(
    name=PACKAGE_NAME,
    version=read_version(),
    description="Decentralised task allocation for heterogeneous UAV fleets",
    license="Apache-2.0",
    python_requires=">=3.10",
    # Namespace-aware discovery, limited to hetuav_ros: a sub-folder of modules that lacks
    # an __init__.py is still packaged (plain find_packages would silently drop it from
    # a colcon / non-editable install). tests/ is never included.
    packages=find_namespace_packages(include=[PACKAGE_NAME, f"{PACKAGE_NAME}.*"], exclude=["*.__pycache__"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
    ],
    # Runtime dependencies are pinned in requirements/*.txt (installed by
    # scripts/setup_env.sh); ROS ones come from package.xml under colcon.
    install_requires=[],
    zip_safe=True,
    entry_points={
        "console_scripts": [
            "hetuav = hetuav_ros.cli:main",
            "uav_node = hetuav_ros.ros.uav_node:main",
            "world_sim = hetuav_ros.ros.world_sim:main",
            "zenoh_node = hetuav_ros.ros.zenoh_nodes:main",
            "hetuav_bridge = hetuav_ros.ros.bridge_node:main",
        ],
    },
)
