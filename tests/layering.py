"""The project's import graph, read from the sources (no imports run), and its rules.

Layers, bottom to top (README, "Layers"):

| layer   | modules                                                    | may import             |
|---------|------------------------------------------------------------|------------------------|
| core    | spsp_sim, spsp_policy, spsp_bridge, but `nodes`, `reports` | core; no ROS at all    |
| reports | spsp_policy.reports (results pages, Table 1, progress)     | core, reports; no ROS  |
| ros     | spsp_ros (topics, QoS, conversion, lifecycle)              | ros; ROS libraries     |
| nodes   | spsp_sim.nodes, spsp_policy.nodes, spsp_bridge.nodes       | core, ros, nodes       |
| bringup | spsp_bringup (launcher, demo)                              | everything             |

The learning core imports no report, so what a results page shows never changes what is
trained or evaluated (an evaluation's fingerprint reads the core alone).

Each colcon package's package.xml must declare, as exec_depend, exactly the packages its code
imports: other spsp packages, ROS packages and Python libraries (by their rosdep keys).

No project module may import itself through others (a cycle), deferred imports and imports for
type checking included: every module reads as built on those below it.
"""

from __future__ import annotations

import ast
import itertools
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

LAYERS = ("core", "reports", "ros", "nodes", "bringup")
MAY_IMPORT = {
    "core": {"core"},
    "reports": {"core", "reports"},
    "ros": {"ros"},
    "nodes": {"core", "ros", "nodes"},
    "bringup": set(LAYERS),
}
NO_ROS = {"core", "reports"}  # layers that run in a plain venv, without ROS
ROS_LIBRARIES = {"rclpy", "builtin_interfaces", "rosidl_runtime_py", "ament_index_python"}
PYTHON_KEYS = {  # import name -> rosdep key, as package.xml names a Python library
    "torch": "python3-torch",
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "pymunk": "python3-pymunk",
    "safetensors": "python3-safetensors",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "tensorboard": "python3-tensorboard",
    "rosbags": "python3-rosbags",
    "mcap": "python3-mcap",
}


def is_ros(top: str) -> bool:
    """A top-level module that only a ROS install provides (messages, rclpy, rosidl, ...)."""
    return top in ROS_LIBRARIES or top.endswith("_msgs") or top.startswith(("rosidl", "rcl"))


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module, absolute
    line: int
    names: tuple[str, ...] = ()  # what `from target import ...` takes from it


def package_of(module: str) -> str:
    return module.split(".")[0]


def layer_of(module: str) -> str | None:
    """The layer of a project module, None for anything else."""
    parts = module.split(".")
    if parts[0] == "spsp_ros":
        return "ros"
    if parts[0] == "spsp_bringup":
        return "bringup"
    if parts[:2] == ["spsp_policy", "reports"]:
        return "reports"
    if parts[0] in ("spsp_sim", "spsp_policy", "spsp_bridge"):
        return "nodes" if len(parts) > 1 and parts[1] == "nodes" else "core"
    return None


def source_modules(src: Path) -> dict[str, Path]:
    """Every Python module of the colcon packages under `src`, by dotted name."""
    found: dict[str, Path] = {}
    for package_xml in sorted(src.glob("*/package.xml")):
        root = package_xml.parent
        for path in sorted(root.glob(f"{root.name}/**/*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def _type_checking_only(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(module: str, path: Path, type_checking: bool = False) -> list[Import]:
    """The modules `module` imports, at any depth of its code (functions included), except
    under `if TYPE_CHECKING:` (unless `type_checking`). `from a import b` is one import of `a`
    naming `b` (b may be a module: `from spsp_policy import reports` imports the reports layer)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_package = path.name == "__init__.py"
    found: list[Import] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _type_checking_only(node) and not type_checking:
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend(Import(module, a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            names = tuple(a.name for a in node.names)
            found.append(Import(module, target, node.lineno, names))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def layer_violations(src: Path) -> list[str]:
    """Imports that run against the layering, one line each (the first wrong target of an
    import statement)."""
    problems: dict[str, str] = {}
    for module, path in source_modules(src).items():
        layer = layer_of(module)
        for imp in imports_of(module, path):
            top = package_of(imp.target)
            where = f"{path.relative_to(src.parent)}:{imp.line}: {module} ({layer})"
            for target in [imp.target, *(f"{imp.target}.{n}" for n in imp.names if n != "*")]:
                target_layer = layer_of(target)
                if target_layer is not None and target_layer not in MAY_IMPORT[layer]:
                    problems.setdefault(where, f"{where} imports {target} ({target_layer})")
            if layer in NO_ROS and (is_ros(top) or top in ("spsp_ros", "spsp_bringup")):
                problems.setdefault(where, f"{where} imports ROS module {imp.target}")
    return list(problems.values())


def module_graph(src: Path) -> dict[str, dict[str, int]]:
    """Each project module's imports of other project modules, with the line of the first:
    `from a import b` imports the module a.b where there is one, else a. Imports under
    `if TYPE_CHECKING:` count: a reader follows them too."""
    modules = source_modules(src)
    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for module, path in modules.items():
        for imp in imports_of(module, path, type_checking=True):
            subs = [f"{imp.target}.{name}" for name in imp.names]
            targets = {t if t in modules else imp.target for t in subs} or {imp.target}
            for target in targets & modules.keys() - {module}:
                graph[module].setdefault(target, imp.line)
    return graph


def import_cycles(src: Path) -> list[str]:
    """The import cycles among the project's modules, one line per group of modules that
    import each other (directly or not): the group, and its shortest cycle from its first module
    with the line of each import."""
    graph = module_graph(src)
    paths = source_modules(src)
    problems = []
    for group in _strongly_connected(graph):
        if len(group) < 2:
            continue
        start = min(group)
        cycle = _path_back(graph, start, group)
        steps = [
            f"{a} ({paths[a].relative_to(src.parent)}:{graph[a][b]})"
            for a, b in itertools.pairwise(cycle)
        ]
        cycle_text = " -> ".join([*steps, start])
        problems.append(f"import cycle among {', '.join(sorted(group))}: {cycle_text}")
    return sorted(problems)


def _strongly_connected(graph: dict[str, dict[str, int]]) -> list[set[str]]:
    """Tarjan's strongly connected components, iteratively (deep graphs need no recursion)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.add(member)
                    if member == node:
                        break
                groups.append(group)
    return groups


def _path_back(graph: dict[str, dict[str, int]], start: str, group: set[str]) -> list[str]:
    """A shortest import path from `start` back to itself inside `group`: [start, ..., start]."""
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(graph[node]):
                if child == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [*reversed(path), start]
                if child in group and child not in previous:
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"{start} is in no cycle of {sorted(group)}")


def exec_depends(package_xml: Path) -> set[str]:
    root = ET.parse(package_xml).getroot()
    return {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag) if e.text}


def needed_depends(src: Path, package: str) -> dict[str, str]:
    """What a package's code imports from outside itself and the standard library, as
    package.xml keys, each with one place that imports it."""
    needed: dict[str, str] = {}
    for module, path in source_modules(src).items():
        if package_of(module) != package:
            continue
        for imp in imports_of(module, path):
            top = package_of(imp.target)
            if top == package or top in sys.stdlib_module_names or top == "__future__":
                continue
            key = PYTHON_KEYS.get(top, top)
            needed.setdefault(key, f"{path.relative_to(src.parent)}:{imp.line}")
    return needed


def started_packages(src: Path, package: str) -> set[str]:
    """The spsp packages whose executables a package starts by name (`ros2 run <pkg> ...`)."""
    names = {xml.parent.name for xml in src.glob("*/package.xml")} - {package}
    found = set()
    for module, path in source_modules(src).items():
        if package_of(module) == package:
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Constant) and node.value in names:
                    found.add(node.value)
    return found


def dependency_problems(src: Path) -> list[str]:
    """Differences between each Python package's package.xml and what its code imports (or,
    for another spsp package, starts)."""
    problems = []
    for package_xml in sorted(src.glob("*/package.xml")):
        package = package_xml.parent.name
        if not (package_xml.parent / "setup.py").exists():
            continue  # ament_cmake (spsp_msgs): its dependencies are its .msg files'
        declared, needed = exec_depends(package_xml), needed_depends(src, package)
        needed.update({p: "started with ros2 run" for p in started_packages(src, package)})
        for key, where in sorted(needed.items()):
            if key not in declared:
                problems.append(f"{package}: {where} imports {key}, not an exec_depend")
        for key in sorted(declared - needed.keys()):
            problems.append(f"{package}: exec_depend {key} is imported nowhere")
    return problems
