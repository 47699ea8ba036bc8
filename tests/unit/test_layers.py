"""The layers of the tree (core, reports, ROS layer, nodes, bringup), its import cycles (none)
and each package.xml's dependencies.

The rules are in tests/layering.py; each is checked on the real tree, and on a small fixture
tree with one wrong import, one cycle or one missing dependency, so that a broken rule is seen
to fail.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import layering

SRC = Path(__file__).resolve().parents[2] / "src"


def test_no_import_runs_against_the_layers() -> None:
    assert layering.layer_violations(SRC) == []


def test_no_module_imports_itself_through_others() -> None:
    assert layering.import_cycles(SRC) == []


def test_every_package_xml_declares_what_its_code_imports() -> None:
    assert layering.dependency_problems(SRC) == []


def test_the_tree_has_every_layer() -> None:
    layers = {layering.layer_of(m) for m in layering.source_modules(SRC)}
    assert layers == set(layering.LAYERS)


def test_learning_core_imports_no_ros() -> None:
    """Every core and reports module, imported for real in a fresh interpreter, loads no ROS
    module."""
    core = sorted(
        m for m in layering.source_modules(SRC) if layering.layer_of(m) in layering.NO_ROS
    )
    assert {"spsp_sim.batched_env", "spsp_policy.ppo", "spsp_bridge.safety"} <= set(core)
    assert "spsp_policy.reports.paper_tables" in core
    code = (
        "import importlib, sys\n"
        f"for m in {core!r}: importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'rosidl_runtime_py', 'spsp_msgs', 'std_msgs', 'spsp_ros', 'spsp_bringup'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_evaluation_loads_no_trainer() -> None:
    """`python -m spsp_policy.evaluate` imports the networks and the actions, not spsp_policy.ppo
    (its trainer, ranks and checkpoints)."""
    code = (
        "import sys\n"
        "import spsp_policy.evaluate\n"
        "assert 'spsp_policy.actions' in sys.modules\n"
        "bad = sorted(m for m in sys.modules if m.startswith('spsp_policy.ppo'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- the rules fail when broken ---------------------------------------------------------------


def _package(src: Path, name: str, modules: dict[str, str], depends: list[str]) -> None:
    root = src / name
    for module, text in modules.items():
        path = root / name / (module.replace(".", "/") + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    (root / "setup.py").write_text("")
    deps = "".join(f"<exec_depend>{d}</exec_depend>" for d in depends)
    (root / "package.xml").write_text(f"<package><name>{name}</name>{deps}</package>")


def _tree(tmp_path: Path, core: str = "", node: str = "", ros: str = "") -> Path:
    src = tmp_path / "src"
    _package(
        src,
        "spsp_sim",
        {"__init__": "", "tasks": core, "nodes.__init__": "", "nodes.sim_node": node},
        ["spsp_ros", "rclpy"],
    )
    _package(src, "spsp_ros", {"__init__": "", "qos": ros}, ["rclpy"])
    return src


GOOD_NODE = "import rclpy\nfrom spsp_ros import qos\nfrom spsp_sim import tasks\n"
GOOD_ROS = "import rclpy\n"


def test_a_good_fixture_tree_passes(tmp_path: Path) -> None:
    src = _tree(tmp_path, core="import math\n", node=GOOD_NODE, ros=GOOD_ROS)
    assert layering.layer_violations(src) == []
    assert layering.dependency_problems(src) == []


def test_core_importing_ros_fails(tmp_path: Path) -> None:
    src = _tree(tmp_path, core="def f():\n    import rclpy\n", node=GOOD_NODE, ros=GOOD_ROS)
    (problem,) = layering.layer_violations(src)
    assert "spsp_sim.tasks (core) imports ROS module rclpy" in problem


def test_core_importing_a_node_or_the_ros_layer_fails(tmp_path: Path) -> None:
    core = "from spsp_sim.nodes import sim_node\nfrom spsp_ros.qos import X\n"
    src = _tree(tmp_path, core=core, node=GOOD_NODE, ros=GOOD_ROS)
    problems = layering.layer_violations(src)
    assert len(problems) == 2
    assert "imports spsp_sim.nodes (nodes)" in problems[0]
    assert "imports spsp_ros.qos (ros)" in problems[1]


def test_ros_layer_importing_the_core_fails(tmp_path: Path) -> None:
    src = _tree(tmp_path, node=GOOD_NODE, ros="from ..spsp_sim import tasks\nimport spsp_sim\n")
    problems = layering.layer_violations(src)
    assert problems and all("(ros) imports spsp_sim" in p for p in problems)


def _policy_tree(tmp_path: Path, core: str = "", reports: str = "") -> Path:
    """spsp_policy with a core module (`networks`) and a reports one (`reports.tables`)."""
    src = tmp_path / "src"
    modules = {"__init__": "", "networks": core, "reports.__init__": "", "reports.tables": reports}
    _package(src, "spsp_policy", modules, [])
    return src


def test_reports_may_import_the_core(tmp_path: Path) -> None:
    reports = "from spsp_policy import networks\nfrom ..networks import X\nimport math\n"
    assert layering.layer_violations(_policy_tree(tmp_path, reports=reports)) == []


def test_core_importing_reports_fails(tmp_path: Path) -> None:
    """However the core names the reports (a module, a package, relative, in a function)."""
    core = (
        "from spsp_policy.reports import tables\n"
        "from spsp_policy import reports\n"
        "from . import reports as r\n"
        "def f():\n"
        "    import spsp_policy.reports.tables\n"
    )
    problems = layering.layer_violations(_policy_tree(tmp_path, core=core))
    assert len(problems) == 4
    assert all("spsp_policy.networks (core) imports spsp_policy.reports" in p for p in problems)
    assert [p.split(":")[1] for p in problems] == ["1", "2", "3", "5"]


def test_reports_importing_ros_or_a_node_fails(tmp_path: Path) -> None:
    reports = "import rclpy\nfrom spsp_policy.nodes import policy_node\n"
    problems = layering.layer_violations(_policy_tree(tmp_path, reports=reports))
    assert len(problems) == 2
    assert "spsp_policy.reports.tables (reports) imports ROS module rclpy" in problems[0]
    assert "imports spsp_policy.nodes (nodes)" in problems[1]


def test_type_checking_imports_are_not_dependencies(tmp_path: Path) -> None:
    ros = "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import spsp_sim.tasks\n"
    src = _tree(tmp_path, node=GOOD_NODE, ros=ros + GOOD_ROS)
    assert layering.layer_violations(src) == []


def test_an_import_cycle_fails(tmp_path: Path) -> None:
    """A cycle of three modules, one of its imports deferred into a function and one only for
    type checking: each counts."""
    modules = {
        "__init__": "",
        "a": "from spsp_sim import b\n",
        "b": "import math\n\n\ndef f():\n    from spsp_sim.c import g\n",
        "c": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from spsp_sim.a import A\n",
        "d": "from spsp_sim import a\n",  # imports the cycle, is in none
    }
    _package(tmp_path / "src", "spsp_sim", modules, [])
    assert layering.import_cycles(tmp_path / "src") == [
        "import cycle among spsp_sim.a, spsp_sim.b, spsp_sim.c: "
        "spsp_sim.a (src/spsp_sim/spsp_sim/a.py:1) -> spsp_sim.b (src/spsp_sim/spsp_sim/b.py:5) "
        "-> spsp_sim.c (src/spsp_sim/spsp_sim/c.py:3) -> spsp_sim.a"
    ]
    (tmp_path / "src/spsp_sim/spsp_sim/c.py").write_text("import math\n")
    assert layering.import_cycles(tmp_path / "src") == []


def test_a_missing_or_unused_exec_depend_fails(tmp_path: Path) -> None:
    node = GOOD_NODE + "from visualization_msgs.msg import Marker\nimport numpy\n"
    src = _tree(tmp_path, node=node, ros="")
    assert layering.dependency_problems(src) == [
        "spsp_ros: exec_depend rclpy is imported nowhere",
        "spsp_sim: src/spsp_sim/spsp_sim/nodes/sim_node.py:5 imports python3-numpy, "
        "not an exec_depend",
        "spsp_sim: src/spsp_sim/spsp_sim/nodes/sim_node.py:4 imports visualization_msgs, "
        "not an exec_depend",
    ]
