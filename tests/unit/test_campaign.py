"""training/campaign.py: the plan covers every Table 1 column, and `ship` ships what it trained.

The campaign is what RESULTS.md's figures come from; a run missing from its plan, or a shipped
file that is not the run's snapshot at its budget, would leave a Table 1 cell unfilled or wrong.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from spsp_policy.networks import METHODS
from spsp_policy.reports.paper import PAPER_METHODS, TABLE1_COLUMNS

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "training"))
import campaign  # noqa: E402


def test_the_plan_fills_every_table1_column_for_the_paper_methods_and_the_variant() -> None:
    runs = campaign.plan()
    order = list(runs)
    for run in runs.values():
        assert run.updates % 10 == 0, run.name  # checkpoints every 5, snapshots at half
        if run.after:  # it waits for a run listed before it
            assert order.index(run.after) < order.index(run.name), run.name
    shipped = [r.ship_as for r in runs.values() if r.ship_as]
    assert len(shipped) == len(set(shipped))
    assert campaign.VARIANT in METHODS
    for method in (*PAPER_METHODS, campaign.VARIANT):
        for column in TABLE1_COLUMNS:
            stem = column.stem(method)
            already = (ROOT / "weights" / f"{stem}.safetensors").is_file()
            assert already or stem in shipped, f"nothing trains {stem}"
    for name in shipped:  # a run's flags train what its name says
        run = next(r for r in runs.values() if r.ship_as == name)
        flags = dict(zip(run.flags[::2], run.flags[1::2], strict=False))
        method, task, *counts = name.rsplit("-", 3 if "wolves" in name else 2)
        assert (flags["--method"], flags["--task"], flags["--n-agents"]) == (
            method,
            task,
            counts[0],
        ), name
        if task == "wolves":
            assert flags["--n-sheep"] == counts[1], name


def test_ship_copies_the_snapshot_at_the_budget_and_evaluates_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A fake finished run whose snapshot at its budget is the shipped spsp-food-3 file: `ship`
    must put it in weights/ and reproduce that file's recorded result, then leave it alone."""
    run = campaign.Run("a-run", campaign.food("spsp", 3), 10, ship_as="spsp-food-3")
    snapshot = tmp_path / run.snapshot(10)
    snapshot.parent.mkdir(parents=True)
    for suffix in (".safetensors", ".json"):
        shutil.copyfile(ROOT / "weights" / f"spsp-food-3{suffix}", snapshot.with_suffix(suffix))
    (tmp_path / run.dir / "policy.json").write_text(json.dumps({"training": {"updates": 9}}))
    (tmp_path / "weights").mkdir()
    (tmp_path / "results").mkdir()
    monkeypatch.setattr(campaign, "ROOT", tmp_path)
    monkeypatch.chdir(tmp_path)

    campaign.ship({run.name: run})  # one update short of its budget: nothing to ship
    assert not (tmp_path / "weights" / "spsp-food-3.safetensors").exists()

    (tmp_path / run.dir / "policy.json").write_text(json.dumps({"training": {"updates": 10}}))
    campaign.ship({run.name: run})
    for suffix in (".safetensors", ".json"):
        got = (tmp_path / "weights" / f"spsp-food-3{suffix}").read_bytes()
        assert got == snapshot.with_suffix(suffix).read_bytes()
    result = json.loads((tmp_path / "results" / "spsp-food-3.json").read_text())
    recorded = json.loads((ROOT / "results" / "spsp-food-3.json").read_text())
    assert result["policy"] == recorded["policy"] == "weights/spsp-food-3.safetensors"
    assert result["spec"]["episodes"] == 500
    assert result["metrics"]["S%"]["mean"] == pytest.approx(
        recorded["metrics"]["S%"]["mean"], abs=recorded["metrics"]["S%"]["ci95"]
    )

    written = (tmp_path / "results" / "spsp-food-3.json").stat().st_mtime_ns
    capsys.readouterr()
    campaign.ship({run.name: run})
    assert "shipped already" in capsys.readouterr().out
    assert (tmp_path / "results" / "spsp-food-3.json").stat().st_mtime_ns == written


FAKE_TRAINER = """
import json, signal, sys, time
from pathlib import Path

flags = dict(zip(sys.argv[1::2], sys.argv[2::2]))  # every flag the campaign passes has a value
run_dir = Path(flags.get("--resume") or flags["--run-dir"])
record = run_dir / "policy.json"
done = json.loads(record.read_text())["training"]["updates"] if record.is_file() else 0
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(True))  # as ppo: after the update
for _ in range(int(flags["--stop-after-updates"])):
    if stop:
        break
    time.sleep(0.1)
    done += 1
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / "ranks").open("a") as out:
        out.write(flags["--ranks"] + "\\n")
    record.with_suffix(".tmp").write_text(json.dumps({"training": {"updates": done}}))
    record.with_suffix(".tmp").replace(record)  # whole, as save_policy writes it
(run_dir / "checkpoint.pt").touch()
"""


@pytest.mark.parametrize("lanes", [1, 2])
def test_a_run_left_alone_goes_on_over_both_lanes(
    lanes: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With two lanes, the last run going must not leave a core idle: a run that starts alone
    starts on two ranks, and one whose partner finished is resumed on two after its update in
    flight; every update is trained once, and none past the budget. One lane: one rank. (The
    short run's 6 updates leave the long one's process time to start and train on one rank.)"""
    trainer = tmp_path / "fake_trainer.py"
    trainer.write_text(FAKE_TRAINER)
    monkeypatch.setattr(campaign, "ROOT", tmp_path)
    monkeypatch.setattr(campaign, "TRAINER", (str(trainer),))
    monkeypatch.setattr(campaign, "POLL_S", 0.05)
    short, long = (
        campaign.Run(name, campaign.food("spsp", 3), updates)
        for name, updates in (("short", 6), ("long", 24))
    )
    alone = campaign.Run("alone", campaign.food("spsp", 3), 4)
    handlers = {
        s: campaign.signal.getsignal(s) for s in (campaign.signal.SIGINT, campaign.signal.SIGTERM)
    }
    try:
        pair = {r.name: r for r in (short, long)}
        assert campaign.train(pair, pair, lanes) == 0
        assert campaign.train({alone.name: alone}, {alone.name: alone}, lanes) == 0
    finally:
        for sig, handler in handlers.items():
            campaign.signal.signal(sig, handler)

    def ranks(run: campaign.Run) -> list[str]:
        return (tmp_path / run.dir / "ranks").read_text().split()

    assert [len(ranks(r)) for r in (short, long, alone)] == [6, 24, 4]
    if lanes == 1:
        assert set(ranks(short) + ranks(long) + ranks(alone)) == {"1"}
        return
    assert ranks(short) == ["1"] * 6 and ranks(alone) == ["2"] * 4
    first_wide = ranks(long).index("2")  # side by side, then alone on both lanes
    assert first_wide >= 1 and set(ranks(long)[:first_wide]) == {"1"}
    assert set(ranks(long)[first_wide:]) == {"2"}
