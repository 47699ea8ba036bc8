"""Each (policy file, spec) evaluated once, reused while nothing it depends on changed, and
journaled as it finishes.

An evaluation recorded in an earlier results.json is reused when its policy file (by sha256),
its spec and the source of the code an evaluation runs are all the same, so a rerun after
shipping one policy evaluates only that one. That code is `spsp_policy.evaluate` and every
module of the learning core it imports, directly or not, at any depth of their code (read
from the sources, nothing imported), and the native sources the core compiles: the ROS nodes,
the trainer's modules that evaluation does not import and this package (which no core module
imports, tests/layering.py) are not part of it. Each new evaluation goes to the journal
(`JOURNAL` in the output folder) at once: a run that is stopped continues where it stopped.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import spsp_policy
import spsp_sim
from spsp_policy.evaluate import EvalSpec, evaluate, format_metrics
from spsp_policy.reports.paper import OBSTACLES

EVALUATION = "spsp_policy.evaluate"  # the module an evaluation starts from
JOURNAL = "evaluations.jsonl"  # in --out: each new evaluation, as it finishes


def _imported(module: str, path: Path) -> Iterator[str]:
    """The modules `module` (at `path`) names in its imports, anywhere in its code; for
    `from a import b`, both `a` and `a.b` (b may be a module)."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package[: len(package) - node.level + 1]
                base = ".".join([*parent, node.module] if node.module else parent)
            yield base
            yield from (f"{base}.{alias.name}" for alias in node.names if alias.name != "*")


def _source_file(module: str, roots: Mapping[str, Path]) -> Path | None:
    """The file of a module of the packages in `roots`; None for any other name (another
    package's module, or a name imported from a module)."""
    top, *rest = module.split(".")
    if top not in roots:
        return None
    base = roots[top].joinpath(*rest)
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if rest and base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def evaluation_sources(roots: Mapping[str, Path], entry: str = EVALUATION) -> list[Path]:
    """The .py files of `entry` and of every module of `roots` it imports, directly or not
    (each module's packages with it, as importing it runs them), then every .c file under
    `roots` (the native code the core compiles on first use)."""
    found: dict[str, Path] = {}
    todo = [entry]
    while todo:
        parts = todo.pop().split(".")
        for depth in range(1, len(parts) + 1):
            module = ".".join(parts[:depth])
            path = None if module in found else _source_file(module, roots)
            if path is not None:
                found[module] = path
                todo.extend(_imported(module, path))
    native = [path for root in roots.values() for path in sorted(root.rglob("*.c"))]
    return sorted(found.values()) + native


def source_digest(roots: Mapping[str, Path], entry: str = EVALUATION) -> str:
    """sha256 of `evaluation_sources` (names, relative to their package, and contents)."""
    digest = hashlib.sha256()
    for path in evaluation_sources(roots, entry):
        top, root = next((t, r) for t, r in roots.items() if path.is_relative_to(r))
        digest.update(f"{top}/{path.relative_to(root).as_posix()}\0".encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def core_roots() -> dict[str, Path]:
    """The learning core's packages an evaluation runs (simulators, networks, sampling)."""
    return {p.__name__: Path(p.__file__).parent for p in (spsp_sim, spsp_policy)}


def code_fingerprint() -> str:
    """The digest of the source an evaluation runs."""
    return source_digest(core_roots())


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _reuse_key(policy_sha256: str, spec: dict[str, Any], code_sha256: str) -> str:
    return json.dumps([policy_sha256, spec, code_sha256], sort_keys=True)


def _recorded_key(node: dict[str, Any]) -> str:
    """The reuse key of a recorded evaluation (results.json's or the journal's)."""
    return _reuse_key(node["policy_sha256"], node["spec"], node["code_sha256"])


def journal_results(path: Path) -> dict[str, dict[str, Any]]:
    """The evaluations an interrupted run appended to its journal, by their reuse key; a line
    cut short by the interruption is skipped."""
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        return {}
    found: dict[str, dict[str, Any]] = {}
    for number, line in enumerate(lines, 1):
        try:
            node = json.loads(line)
            found[_recorded_key(node)] = node
        except (ValueError, KeyError, TypeError):
            print(f"{path}:{number}: not a whole evaluation, skipped", file=sys.stderr)
    return found


def previous_results(path: Path) -> dict[str, dict[str, Any]]:
    """The evaluations of an earlier results.json that can be reused, by their reuse key; none
    (with a warning, the file left as it is until it is rewritten) if it cannot be read."""
    try:
        earlier = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as error:
        print(f"{path}: not reused, evaluating everything ({error})", file=sys.stderr)
        return {}
    found: dict[str, dict[str, Any]] = {}

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            if {"policy_sha256", "code_sha256", "spec", "metrics"} <= node.keys():
                found[_recorded_key(node)] = node
                return
            for value in node.values():
                walk(value)

    walk(earlier.get("table1") if isinstance(earlier, dict) else None)
    walk(earlier.get("fig3") if isinstance(earlier, dict) else None)
    return found


@dataclass
class Evaluator:
    """Evaluates each (policy file, spec) once: Fig. 3's diagonal is Table 1's food row; an
    identical evaluation in `previous` (same file contents, spec and evaluation source) is
    reused. Each new one is appended to `journal` at once, so an interrupted run loses none."""

    episodes: int
    seed: int
    workers: int = 1
    previous: dict[str, dict[str, Any]] = field(default_factory=dict)
    journal: Path | None = None
    latency: dict[str, Any] = field(default_factory=dict)  # EvalSpec's latency fields
    cache: dict[tuple[Path, EvalSpec], dict[str, Any]] = field(default_factory=dict)
    code_sha256: str = field(default_factory=lambda: code_fingerprint())
    evaluated: int = 0
    reused: int = 0

    def __call__(
        self, path: Path, method: str, task: str, n: int, m: int = 1, backend: str = "mpe"
    ) -> dict[str, Any]:
        spec = EvalSpec(
            task,
            n,
            n_sheep=m,
            n_obstacles=OBSTACLES,
            episodes=self.episodes,
            seed=self.seed,
            backend=backend,
            **self.latency,
        )
        if (path, spec) in self.cache:
            return self.cache[(path, spec)]
        policy_sha256 = _file_sha256(path)
        earlier = self.previous.get(_reuse_key(policy_sha256, spec.record(), self.code_sha256))
        if earlier is not None and earlier.get("method") == method:
            result = dict(earlier, policy=str(path))
            self.reused += 1
        else:
            started = time.perf_counter()
            result = evaluate(path, spec, self.workers)
            if result["method"] != method:
                raise ValueError(f"{path}: holds a {result['method']} policy, not {method}")
            wall = time.perf_counter() - started
            print(f"{path.name}: {format_metrics(result)} [{wall:.1f} s]", file=sys.stderr)
            result.update(policy_sha256=policy_sha256, code_sha256=self.code_sha256)
            self.evaluated += 1
            if self.journal is not None:
                with self.journal.open("a") as f:
                    f.write(json.dumps(result) + "\n")
                    f.flush()
                    os.fsync(f.fileno())  # on disk: minutes of work, kept across a power cut
        self.cache[(path, spec)] = result
        return result
