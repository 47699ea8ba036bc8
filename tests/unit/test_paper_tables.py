"""spsp_policy.reports lays out the paper's Table 1 and Fig. 3; evaluate's pymunk backend is
sound."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import torch

from spsp_policy import evaluate as ev
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy
from spsp_policy.reports import evaluations, paper, targets
from spsp_policy.reports import fig3 as figure
from spsp_policy.reports import paper_tables as pt
from spsp_sim.batched_env import BatchedSwarmEnv

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "weights" / "transfer-food-3.safetensors"


def _tables(markdown: str) -> list[list[list[str]]]:
    """The markdown tables of a page, as rows of cells."""
    tables, rows = [], []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            tables.append([r for r in rows if not set("".join(r)) <= set("-")])
            rows = []
    return tables


def _row(table: list[list[str]], method: str, source: str) -> list[str]:
    return next(r[2:] for r in table if r[:2] == [method, source])


def _test_fig3_on(monkeypatch: pytest.MonkeyPatch, sizes: tuple[int, ...]) -> None:
    """Fig. 3 (and the targets read from it) tested on `sizes` only."""
    for module in (figure, targets):
        monkeypatch.setattr(module, "FIG3_TESTED", sizes)


def test_table1_has_the_papers_ten_columns_and_values(tmp_path: Path) -> None:
    pt.build(tmp_path / "no-weights", tmp_path / "out", episodes=2)  # nothing to evaluate
    food, wolves = _tables((tmp_path / "out" / "table1.md").read_text())
    assert food[0][2:] == ["n = 3", "n = 6", "n = 12", "n = 18", "n = 24"]
    assert wolves[0][2:] == [f"n = {n}, l = 2 (m = {n // 3})" for n in (3, 6, 9, 12, 15)]
    assert wolves[1][2:4] == ["m = 1/m = 2", "m = 1/m = 2/m = 3"]
    # spot checks against the paper's text, then every transcribed value is printed
    assert _row(food, "TRANSFER", "paper")[0] == "97.6/-3.92/14.01"
    assert _row(food, "SPSP", "paper")[4] == "99.4/-0.64/15.58"
    assert _row(wolves, "SPSP", "paper")[0] == "0.129/-0.010"
    assert _row(wolves, "TRANSFER", "paper")[4] == "-1.282/-1.158/-1.083"
    for method in ("TRANSFER", "SPSP"):
        printed = _row(food, method, "paper") + _row(wolves, method, "paper")
        expected = [
            *paper.PAPER_TABLE1["food"][method.lower()].values(),
            *paper.PAPER_TABLE1["wolves"][method.lower()].values(),
        ]
        assert len(printed) == 10
        for cell, values in zip(printed, expected, strict=True):
            assert [float(v) for v in cell.split("/")] == list(values)
    for column in paper.TABLE1_COLUMNS[5:]:  # one paper score per generalization column
        assert len(paper.PAPER_TABLE1["wolves"]["spsp"][column.n]) == len(column.tested_sheep)


def test_missing_policies_say_not_trained_and_variants_get_rows(tmp_path: Path) -> None:
    weights = tmp_path / "weights"
    weights.mkdir()
    for suffix in (".safetensors", ".json"):
        (weights / f"transfer-food-3{suffix}").symlink_to(SMALL.with_suffix(suffix))
    net = build_network(NetworkConfig.for_method("spsp-skip", hidden=16))
    save_policy(
        weights / "spsp-skip-food-6.safetensors", net, {"task": {"name": "food", "n_agents": 6}}
    )
    results = pt.build(weights, tmp_path / "out", episodes=4, seed=3)
    food, wolves = _tables((tmp_path / "out" / "table1.md").read_text())
    mpe, pymunk = _row(food, "TRANSFER", "mpe"), _row(food, "TRANSFER", "pymunk")
    assert mpe[1:] == pymunk[1:] == [paper.NOT_TRAINED] * 4
    assert 0 <= float(mpe[0].split("/")[0]) <= 100
    assert all(part[0] in "+-" for part in _row(food, "TRANSFER", "pymunk - mpe")[0].split("/"))
    assert _row(food, "SPSP", "mpe") == [paper.NOT_TRAINED] * 5
    assert _row(wolves, "TRANSFER", "pymunk") == [paper.NOT_TRAINED] * 5
    skip = _row(food, "SPSP-SKIP", "mpe")  # a shipped variant: measured rows, no paper row
    assert skip[1] != paper.NOT_TRAINED and skip[0] == paper.NOT_TRAINED
    assert not any(r[:2] == ["SPSP-SKIP", "paper"] for r in food)
    assert results["table1"]["food"]["spsp-food-3"] is None
    assert results["fig3"]["spsp-food-3"] is None
    assert set(results["fig3"]["transfer-food-3"]) == {f"n={t}" for t in paper.FIG3_TESTED}
    fig3 = (tmp_path / "out" / "fig3.md").read_text()
    assert "| 6 (not trained) |" in fig3 and "| 3 | **" in fig3


def test_pymunk_backend_plays_a_shipped_policy_deterministically() -> None:
    spec = ev.EvalSpec("food", 3, episodes=20, num_envs=10, seed=5, backend="pymunk")
    first, again = ev.evaluate(SMALL, spec), ev.evaluate(SMALL, spec, workers=2)
    assert first["backend"] == "pymunk" and first["spec"]["backend"] == "pymunk"
    assert first["metrics"] == again["metrics"]  # same seed, any number of workers
    assert 70.0 <= first["metrics"]["S%"]["mean"] <= 100.0
    mpe = ev.evaluate(SMALL, ev.EvalSpec("food", 3, episodes=20, num_envs=10, seed=5))
    assert mpe["backend"] == "mpe" and mpe["metrics"] != first["metrics"]  # other physics


def test_one_mpe_play_gives_the_evaluations_records_and_starts() -> None:
    # sampled actions: keeping the starts must not move the action stream
    net, _ = load_policy(SMALL)
    spec = ev.EvalSpec("food", 3, episodes=20, num_envs=10, seed=5)
    records, starts = ev.mpe_episodes_and_starts(net, spec)
    assert records == ev.run_episodes(net, spec)
    again = ev.mpe_episode_starts(net, spec)
    assert len(starts) == len(again) == 20
    assert all(torch.equal(a.pos, b.pos) for a, b in zip(starts, again, strict=True))


def test_pymunk_episodes_start_where_the_mpe_ones_do() -> None:
    # greedy actions: replaying each recorded start in MPE must give back its episode
    net, _ = load_policy(SMALL)
    spec = ev.EvalSpec("food", 3, episodes=20, num_envs=10, seed=5, greedy=True)
    records, starts = ev.run_episodes(net, spec), ev.mpe_episode_starts(net, spec)
    assert len(starts) == 20 and not torch.equal(starts[0].pos, starts[1].pos)
    env = BatchedSwarmEnv(spec.make_task(net.config.num_actions), 20)
    env.state = replace(
        starts[0], **{k: torch.cat([getattr(s, k) for s in starts]) for k in starts[0].tensors()}
    )
    replayed: dict[int, tuple[int, bool]] = {}
    with torch.no_grad():
        while len(replayed) < 20:
            result = env.step(net(env.observe()).logits.argmax(-1))
            for e in result.done.nonzero().flatten().tolist():
                replayed.setdefault(e, (int(result.episode_length[e]), bool(result.success[e])))
    assert [replayed[e] for e in range(20)] == [(r.length, r.success) for r in records]


def test_unknown_backend_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="unknown backend 'box2d'; choose one of mpe, pymunk"):
        ev.EvalSpec("food", 3, backend="box2d")
    with pytest.raises(SystemExit):
        ev.main(["--policy", str(SMALL), "--task", "food", "--n", "3", "--backend", "box2d"])
    assert "invalid choice: 'box2d'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        pt.main(["--backends", "mpe,box2d"])
    assert "'mpe,box2d': a comma list of mpe, pymunk" in capsys.readouterr().err


def test_fig3_png_has_the_matrix_of_trained_and_tested_sizes(tmp_path: Path) -> None:
    def result(s_percent: float) -> dict:
        return {"metrics": {"S%": {"mean": s_percent, "ci95": 1.0, "count": 10}}}

    fig3 = {"spsp-food-12": {f"n={t}": result(t + 0.5) for t in paper.FIG3_TESTED}}
    grids = {m: figure.fig3_grid(fig3, m) for m in ("transfer", "spsp")}
    drawn = figure.plot_fig3(grids, tmp_path / "fig3.png")
    tested = len(paper.FIG3_TESTED)
    assert [d.shape for d in drawn] == [(5, tested), (5, tested)]
    assert np.isnan(drawn[0]).all()  # TRANSFER: nothing trained
    last = paper.FIG3_TESTED[-1]
    assert drawn[1][2, -1] == last + 0.5 and drawn[1][2, 0] == 3.5  # trained 12, tested 48, 3
    assert np.isnan(np.delete(drawn[1], 2, axis=0)).all()
    image = matplotlib.image.imread(tmp_path / "fig3.png")
    assert image.shape[1] > 2 * image.shape[0]  # two panels side by side


def test_a_rerun_reuses_only_evaluations_whose_inputs_are_unchanged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    weights, out = tmp_path / "weights", tmp_path / "out"
    weights.mkdir()
    policy = weights / "transfer-food-3.safetensors"
    policy.write_bytes(SMALL.read_bytes())
    (weights / "transfer-food-3.json").write_bytes(SMALL.with_suffix(".json").read_bytes())
    runs: list[tuple[str, int]] = []

    def counting(path: Path, spec: ev.EvalSpec, workers: int = 1) -> dict:
        runs.append((Path(path).name, spec.n_agents))
        return ev.evaluate(path, spec, workers)

    monkeypatch.setattr(evaluations, "evaluate", counting)
    _test_fig3_on(monkeypatch, (3, 6))  # quicker; the same code paths

    def build(**kwargs: object) -> dict:
        runs.clear()
        return pt.build(weights, out, episodes=2, seed=3, backends=("mpe",), **kwargs)

    first = build()
    assert len(runs) == len(figure.FIG3_TESTED)  # Table 1's cell is Fig. 3's diagonal
    tables = (out / "table1.md").read_text(), (out / "fig3.md").read_text()
    assert build() == first and runs == []  # nothing changed: nothing evaluated, same files
    assert ((out / "table1.md").read_text(), (out / "fig3.md").read_text()) == tables
    assert "0 evaluations run, 2 reused" in capsys.readouterr().err
    assert build(fresh=True) == first and len(runs) == len(figure.FIG3_TESTED)

    # another policy under the same name, a changed core source, another spec, an unreadable
    # results.json: each evaluates again
    net = build_network(NetworkConfig.for_method("transfer", hidden=16))
    save_policy(policy, net, {"task": {"name": "food", "n_agents": 3}})
    assert (
        build()["table1"]["food"]["transfer-food-3"] != first["table1"]["food"]["transfer-food-3"]
    )
    assert len(runs) == len(figure.FIG3_TESTED)
    monkeypatch.setattr(evaluations, "code_fingerprint", lambda: "another evaluation code")
    build()
    assert len(runs) == len(figure.FIG3_TESTED)
    build()
    assert runs == []
    runs.clear()
    pt.build(weights, out, episodes=3, seed=3, backends=("mpe",))
    assert len(runs) == len(figure.FIG3_TESTED)
    (out / "results.json").write_text('{"table1": {"food": ')
    build()
    assert len(runs) == len(figure.FIG3_TESTED)
    assert "results.json: not reused, evaluating everything" in capsys.readouterr().err


def test_an_interrupted_run_continues_where_it_stopped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each evaluation is journaled as it finishes: a run stopped after some (Ctrl-C, the end of
    a session) evaluates only the rest when started again, and a line cut short is skipped."""
    weights, out = tmp_path / "weights", tmp_path / "out"
    weights.mkdir()
    for suffix in (".safetensors", ".json"):
        (weights / f"transfer-food-3{suffix}").write_bytes(SMALL.with_suffix(suffix).read_bytes())
    _test_fig3_on(monkeypatch, (3, 6, 9))
    runs: list[int] = []
    stop_after = [2]

    def stopping(path: Path, spec: ev.EvalSpec, workers: int = 1) -> dict:
        if len(runs) == stop_after[0]:
            raise KeyboardInterrupt
        runs.append(spec.n_agents)
        return ev.evaluate(path, spec, workers)

    monkeypatch.setattr(evaluations, "evaluate", stopping)
    build = lambda: pt.build(weights, out, episodes=2, seed=3, backends=("mpe",))  # noqa: E731
    with pytest.raises(KeyboardInterrupt):
        build()
    assert not (out / "results.json").exists()
    with (out / evaluations.JOURNAL).open("a") as f:
        f.write('{"policy_sha256": "cut sh')  # killed mid-line
    stop_after[0] = 99
    done = build()
    assert runs == [3, 6, 9]  # 3 and 6 from the first run, 9 only now
    assert not (out / evaluations.JOURNAL).exists()  # all of it is in results.json
    runs.clear()
    assert pt.build(weights, out, episodes=2, seed=3, backends=("mpe",), fresh=True) == done


EVALUATE = "def evaluate() -> None:\n    from spsp_policy import networks\n"


def test_the_code_fingerprint_covers_evaluation_code_not_reporting(tmp_path: Path) -> None:
    """The fingerprint reads `evaluate` and what it imports (at any depth, a function's import
    too) and the native sources; reporting, nodes and a module it does not import are not
    part of it."""
    core = tmp_path / "spsp_policy"
    for folder in ("nodes", "reports", "ppo"):
        (core / folder).mkdir(parents=True)
    (core / "evaluate.py").write_text(EVALUATE)
    left_out = ("reports/paper_tables.py", "nodes/policy_node.py", "ppo/train.py", "README.md")
    for name in ("networks.py", "_fused.c", *left_out):
        (core / name).write_text("x = 1\n")
    roots = {"spsp_policy": core}
    before = evaluations.source_digest(roots)
    for name in left_out:
        (core / name).write_text("x = 2\n")
    assert evaluations.source_digest(roots) == before
    for name in ("networks.py", "_fused.c", "evaluate.py"):
        (core / name).write_text((core / name).read_text() + "x = 3\n")
        assert evaluations.source_digest(roots) != before
        before = evaluations.source_digest(roots)
    (core / "evaluate.py").rename(core / "evaluation.py")
    assert evaluations.source_digest(roots) != before
    assert len(evaluations.code_fingerprint()) == 64


def test_the_fingerprint_reads_every_core_module_an_evaluation_loads() -> None:
    """On the real tree: every learning-core module that importing `spsp_policy.evaluate` loads
    (in a fresh interpreter) is read, and no reporting or node module is."""
    roots = evaluations.core_roots()
    read = set(evaluations.evaluation_sources(roots))
    code = (
        "import sys, spsp_policy.evaluate\n"
        "print('\\n'.join(m.__file__ for n, m in list(sys.modules.items())\n"
        "                 if n.split('.')[0] in ('spsp_sim', 'spsp_policy')))\n"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout.split()
    assert {"evaluate.py", "networks.py", "batched_env.py", "pymunk_world.py"} <= {
        Path(f).name for f in loaded
    }
    assert {Path(f) for f in loaded} <= read
    assert {"_fused.c", "_assignment.c"} <= {p.name for p in read}
    relative = [p.relative_to(r) for p in read for r in roots.values() if p.is_relative_to(r)]
    assert not [p for p in relative if p.parts[0] in ("reports", "nodes")]


def _result(**means: float) -> dict:
    """An evaluation's result with these means (S: S%)."""
    metrics = {
        ("S%" if k == "S" else k): {"mean": v, "ci95": 0.5, "count": 500} for k, v in means.items()
    }
    return {"metrics": metrics}


def test_targets_are_judged_by_the_issues_rules() -> None:
    methods = ["transfer", "spsp", "spsp-skip"]
    table = {"food": {}, "wolves": {}}
    for column in paper.TABLE1_COLUMNS:
        for method in methods:
            table[column.task][column.stem(method)] = None
    table["food"]["transfer-food-12"] = {"mpe": _result(S=99.5, MEL=13.0)}  # paper: 13.65
    table["food"]["spsp-food-12"] = {"mpe": _result(S=98.9, MEL=12.5)}  # paper: 12.51
    table["food"]["spsp-skip-food-12"] = {"mpe": _result(S=99.0, MEL=20.0)}
    for method, scores in (("transfer", (0.3, 0.6)), ("spsp", (0.4, 0.5))):
        for column, score in zip(paper.TABLE1_COLUMNS[5:7], scores, strict=True):
            table["wolves"][column.stem(method)] = {
                f"m={k}": {"mpe": _result(Score=score if k == column.m else 9.0)}
                for k in column.tested_sheep
            }
    fig3 = dict.fromkeys(table["food"])
    fig3["transfer-food-6"] = {
        f"n={t}": _result(S=99.5 if t == 9 else 95.0) for t in paper.FIG3_TESTED
    }
    fig3["spsp-food-6"] = {f"n={t}": _result(S=90.0) for t in paper.FIG3_TESTED}
    fig3["spsp-skip-food-6"] = {
        f"n={t}": _result(S=95.0 if t == 12 else 1.0) for t in paper.FIG3_TESTED
    }
    food, wolves, cells = _tables("\n".join(targets.targets_markdown(table, fig3, methods, "mpe")))

    def row(table: list[list[str]], *key: str) -> list[str]:
        return next(r for r in table if tuple(r[: len(key)]) == key)

    assert row(food, "TRANSFER", "12")[-2:] == ["met", "met"]
    assert row(food, "SPSP", "12")[-2:] == ["**missed**", "met"]  # 98.9 < 99; 12.5 <= 12.51
    assert row(food, "SPSP-SKIP", "12")[-2:] == ["met", "**missed**"]  # the paper's SPSP MEL
    assert row(food, "SPSP", "18")[-2:] == [paper.NOT_TRAINED] * 2
    assert row(wolves, "SPSP", "3, 1")[-1] == "met"  # 0.4 > 0.3, on the trained prey count
    assert row(wolves, "SPSP", "6, 2")[-1] == "**missed**"  # 0.5 < 0.6 (m +- 1 would win)
    assert row(cells, "6", "6")[2:] == ["spsp", "90.0 ± 0.5", "95.0 ± 0.5", "**missed**"]
    assert row(cells, "6", "12")[2:] == ["spsp-skip", "95.0 ± 0.5", "95.0 ± 0.5", "met (equal)"]
    assert row(cells, "6", "3")[-1] == "**missed**"
    assert not any(r[:2] == ["6", "9"] for r in cells)  # TRANSFER at 99.5: no target there
    summary = targets.targets_markdown(table, fig3, methods, "mpe")[2]
    # counted: TRANSFER 12 (2 met), SPSP 12 (1 of 2), wolves (1 of 2), Fig. 3 n = 6 row
    # (7 cells: 6 -> 3, 6, 12, 18, 24, 30, 48; only 6 -> 12 met); SPSP-SKIP's own rows are not
    assert summary.startswith("5 of 13 targets met")


def _small_weights(tmp_path: Path) -> Path:
    """A weights folder with one small shipped policy: quick tables."""
    weights = tmp_path / "weights"
    weights.mkdir()
    for suffix in (".safetensors", ".json"):
        (weights / f"transfer-food-3{suffix}").symlink_to(SMALL.with_suffix(suffix))
    return weights


def test_the_page_gets_the_tables_in_its_own_section(tmp_path: Path) -> None:
    weights = _small_weights(tmp_path)
    page = tmp_path / "RESULTS.md"
    page.write_text("# Results\n\nHand-written words.\n")
    for _ in range(2):
        pt.build(weights, tmp_path / "results", episodes=2, backends=("mpe",), page=page)
    text = page.read_text()
    assert text.startswith("# Results\n\nHand-written words.\n\n<!-- paper_tables -->")
    assert text.count("<!-- paper_tables -->") == 1 and text.endswith("<!-- /paper_tables -->\n")
    for heading in (
        "### Table 1 (measured)",
        "#### Sheep food collection",
        "### Fig. 3",
        "### Targets (issue 12)",
        "![Fig. 3](results/fig3.png)",
    ):
        assert heading in text
    assert (tmp_path / "results" / "targets.md").read_text().startswith("# Targets (issue 12)")


def test_tables_played_with_a_delay_go_to_their_own_section(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """RESULTS.md holds Table 1 without and with a one-tick delay: the delayed run must not
    replace the plain one's section, nor a later plain run the delayed one's."""
    _test_fig3_on(monkeypatch, (3,))
    weights = _small_weights(tmp_path)
    page = tmp_path / "RESULTS.md"
    page.write_text("# Results\n")
    delayed = {"delay_ticks": (1.0, 1.0), "drop_vectors": 0.0, "pose_noise": 0.0}
    delayed |= {"velocity_noise": 0.0}
    plain_out, delayed_out = tmp_path / "results", tmp_path / "results" / "delay1"
    pt.build(weights, plain_out, episodes=2, backends=("mpe",), page=page)
    pt.build(weights, delayed_out, episodes=2, backends=("mpe",), page=page, latency=delayed)
    pt.build(weights, plain_out, episodes=2, backends=("mpe",), page=page)
    text = page.read_text()
    assert text.count("<!-- paper_tables -->") == text.count("<!-- /paper_tables -->") == 1
    assert text.count("<!-- paper_tables_latency -->") == 1
    plain = text.split("<!-- paper_tables -->")[1].split("<!-- /paper_tables -->")[0]
    late = text.split("<!-- paper_tables_latency -->")[1].split("<!-- /paper_tables_latency")[0]
    assert "played with latency" not in plain
    assert "played with latency" in late and "delay_ticks [1.0, 1.0]" in late
    assert "](results/delay1/fig3.png)" in late
