"""paper_tables lays out the paper's Table 1 and Fig. 3; evaluate's pymunk backend is sound."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
import torch

from spsp_policy import evaluate as ev
from spsp_policy import paper_tables as pt
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy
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
            *pt.PAPER_TABLE1["food"][method.lower()].values(),
            *pt.PAPER_TABLE1["wolves"][method.lower()].values(),
        ]
        assert len(printed) == 10
        for cell, values in zip(printed, expected, strict=True):
            assert [float(v) for v in cell.split("/")] == list(values)
    for column in pt.TABLE1_COLUMNS[5:]:  # one paper score per generalization column
        assert len(pt.PAPER_TABLE1["wolves"]["spsp"][column.n]) == len(column.tested_sheep)


def test_missing_policies_say_not_trained_and_variants_get_rows(tmp_path: Path) -> None:
    weights = tmp_path / "weights"
    weights.mkdir()
    for suffix in (".safetensors", ".json"):
        (weights / f"transfer-food-3{suffix}").symlink_to(SMALL.with_suffix(suffix))
    net = build_network(NetworkConfig.for_method("spsp-skip", hidden=16))
    save_policy(weights / "spsp-skip-food-6.safetensors", net,
                {"task": {"name": "food", "n_agents": 6}})  # fmt: skip
    results = pt.build(weights, tmp_path / "out", episodes=4, seed=3)
    food, wolves = _tables((tmp_path / "out" / "table1.md").read_text())
    mpe, pymunk = _row(food, "TRANSFER", "mpe"), _row(food, "TRANSFER", "pymunk")
    assert mpe[1:] == pymunk[1:] == [pt.NOT_TRAINED] * 4
    assert 0 <= float(mpe[0].split("/")[0]) <= 100
    assert all(part[0] in "+-" for part in _row(food, "TRANSFER", "pymunk - mpe")[0].split("/"))
    assert _row(food, "SPSP", "mpe") == [pt.NOT_TRAINED] * 5
    assert _row(wolves, "TRANSFER", "pymunk") == [pt.NOT_TRAINED] * 5
    skip = _row(food, "SPSP-SKIP", "mpe")  # a shipped variant: measured rows, no paper row
    assert skip[1] != pt.NOT_TRAINED and skip[0] == pt.NOT_TRAINED
    assert not any(r[:2] == ["SPSP-SKIP", "paper"] for r in food)
    assert results["table1"]["food"]["spsp-food-3"] is None
    assert results["fig3"]["spsp-food-3"] is None
    assert set(results["fig3"]["transfer-food-3"]) == {f"n={t}" for t in pt.FIG3_TESTED}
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

    fig3 = {"spsp-food-12": {f"n={t}": result(t + 0.5) for t in pt.FIG3_TESTED}}
    grids = {m: pt.fig3_grid(fig3, m) for m in ("transfer", "spsp")}
    drawn = pt.plot_fig3(grids, tmp_path / "fig3.png")
    assert [d.shape for d in drawn] == [(5, 7), (5, 7)]
    assert np.isnan(drawn[0]).all()  # TRANSFER: nothing trained
    assert drawn[1][2, 6] == 30.5 and drawn[1][2, 0] == 3.5  # trained 12, tested 30 and 3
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

    monkeypatch.setattr(pt, "evaluate", counting)
    monkeypatch.setattr(pt, "FIG3_TESTED", (3, 6))  # quicker; the same code paths

    def build(**kwargs: object) -> dict:
        runs.clear()
        return pt.build(weights, out, episodes=2, seed=3, backends=("mpe",), **kwargs)

    first = build()
    assert len(runs) == len(pt.FIG3_TESTED)  # Table 1's cell is Fig. 3's diagonal
    tables = (out / "table1.md").read_text(), (out / "fig3.md").read_text()
    assert build() == first and runs == []  # nothing changed: nothing evaluated, same files
    assert ((out / "table1.md").read_text(), (out / "fig3.md").read_text()) == tables
    assert "0 evaluations run, 2 reused" in capsys.readouterr().err
    assert build(fresh=True) == first and len(runs) == len(pt.FIG3_TESTED)

    # another policy under the same name, a changed core source, another spec, an unreadable
    # results.json: each evaluates again
    net = build_network(NetworkConfig.for_method("transfer", hidden=16))
    save_policy(policy, net, {"task": {"name": "food", "n_agents": 3}})
    assert (
        build()["table1"]["food"]["transfer-food-3"] != first["table1"]["food"]["transfer-food-3"]
    )
    assert len(runs) == len(pt.FIG3_TESTED)
    monkeypatch.setattr(pt, "code_fingerprint", lambda: "another evaluation code")
    build()
    assert len(runs) == len(pt.FIG3_TESTED)
    build()
    assert runs == []
    runs.clear()
    pt.build(weights, out, episodes=3, seed=3, backends=("mpe",))
    assert len(runs) == len(pt.FIG3_TESTED)
    (out / "results.json").write_text('{"table1": {"food": ')
    build()
    assert len(runs) == len(pt.FIG3_TESTED)
    assert "results.json: not reused, evaluating everything" in capsys.readouterr().err


def test_the_code_fingerprint_covers_evaluation_code_not_reporting(tmp_path: Path) -> None:
    core = tmp_path / "spsp_policy"
    (core / "nodes").mkdir(parents=True)
    for name in ("evaluate.py", "_fused.c", "paper_tables.py", "nodes/policy_node.py"):
        (core / name).write_text("x = 1\n")
    (core / "README.md").write_text("words\n")
    before = pt.source_digest([core])
    for name in ("paper_tables.py", "nodes/policy_node.py", "README.md"):
        (core / name).write_text("x = 2\n")
    assert pt.source_digest([core]) == before
    for name in ("evaluate.py", "_fused.c"):
        (core / name).write_text("x = 3\n")
        assert pt.source_digest([core]) != before
        before = pt.source_digest([core])
    (core / "evaluate.py").rename(core / "evaluation.py")
    assert pt.source_digest([core]) != before
    assert len(pt.code_fingerprint()) == 64
