"""``colcon build`` of the ament_python package installs the nodes, launch and config files.

Only the ikt_ros package is built (``--base-paths <repo>``: colcon stops at the root
``package.xml``, so the ament_cmake interface package in msg_schemas/, which needs ROS, is not
found). colcon-ros's ament_python build runs without a ROS installation. Skipped when colcon is
not installed (``pip install colcon-common-extensions colcon-ros``, the ``dev`` extra).
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NODES = ("feature_extractor", "transfer_node", "bag_replay")
IGNORE = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "out", "results",
                                "*.egg-info", "__pycache__", ".mypy_cache", ".ruff_cache",
                                ".pytest_cache", ".hypothesis")


def _colcon() -> str:
    pytest.importorskip("colcon_core", reason="colcon is not installed")
    exe = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
    if exe is None:
        pytest.skip("colcon_core is importable but the colcon command is not on PATH")
    return exe


def test_colcon_build_installs_everything(tmp_path: Path) -> None:
    colcon = _colcon()
    src = tmp_path / "src" / "ikt_ros"
    shutil.copytree(REPO, src, ignore=IGNORE, symlinks=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("COLCON")}
    env["COLCON_LOG_PATH"] = str(tmp_path / "log")
    proc = subprocess.run(
        [colcon, "build", "--base-paths", str(src), "--build-base", str(tmp_path / "build"),
         "--install-base", str(tmp_path / "install"), "--event-handlers", "console_direct-"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "1 package finished" in proc.stdout + proc.stderr
    prefix = tmp_path / "install" / "ikt_ros"
    for name in (*NODES, "ikt"):
        exe = prefix / "lib" / "ikt_ros" / name
        assert exe.is_file(), f"{exe} not installed"
        assert os.access(exe, os.X_OK)
    (entry_points,) = prefix.glob("lib/python*/site-packages/ikt_ros*/entry_points.txt")
    for name in NODES:
        assert f"{name} = ikt_ros.nodes.{name}:main" in entry_points.read_text()
    share = prefix / "share" / "ikt_ros"
    assert (share / "package.xml").is_file()
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "ikt_ros").is_file()
    launch = sorted(p.name for p in (share / "launch").glob("*.launch.py"))
    assert launch == ["live_pipeline.launch.py", "replay_pipeline.launch.py"]
    config = {p.name for p in (share / "config").glob("*.yaml")}
    assert {"ur5.yaml", "baxter.yaml", "ur5_nodes.yaml", "baxter_nodes.yaml"} <= config
    assert any((share / "msg_schemas" / "msg").glob("*.msg"))
    assert not (tmp_path / "install" / "ikt_ros_msgs").exists()  # msg_schemas needs ROS


def test_launch_files_use_the_installed_executables() -> None:
    """Static check (launch cannot be imported here): every Node action names a console script."""
    setup = (REPO / "setup.py").read_text(encoding="utf-8")
    for path in sorted((REPO / "launch").glob("*.launch.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
        assert "generate_launch_description" in functions, path
        executables = {
            kw.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
            for kw in n.keywords
            if kw.arg == "executable" and isinstance(kw.value, ast.Constant)}
        assert executables, path
        for exe in executables:
            assert f'"{exe} = ikt_ros.nodes.{exe}:main"' in setup, (path, exe)
