"""The demo picks the shipped policy of the method asked for, by the size in its file name.

A method whose name has a hyphen (spsp-rt, spsp-skip) once matched no file at all: the size was
read as the name's third part, which for spsp-rt-food-6 is "food".
"""

from __future__ import annotations

from pathlib import Path

import pytest

from spsp_bringup import demo
from spsp_policy.reports.paper import parse_policy_name

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def shipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    for stem in ("spsp-food-6", "spsp-rt-food-3", "spsp-rt-food-12", "spsp-wolves-6-2"):
        for suffix in (".safetensors", ".json"):
            (tmp_path / f"{stem}{suffix}").write_text("")
    monkeypatch.setattr(demo, "SHIPPED", tmp_path)
    monkeypatch.setattr(demo, "INTERIM", tmp_path / "no-runs")
    return tmp_path


def test_the_largest_shipped_size_that_fits_of_that_method(shipped: Path) -> None:
    assert demo.pick_weights("spsp-rt", "food", 6) == shipped / "spsp-rt-food-3.safetensors"
    assert demo.pick_weights("spsp-rt", "food", 12) == shipped / "spsp-rt-food-12.safetensors"
    assert demo.pick_weights("spsp", "food", 12) == shipped / "spsp-food-6.safetensors"
    assert demo.pick_weights("spsp", "wolves", 9) == shipped / "spsp-wolves-6-2.safetensors"


def test_no_policy_of_that_method_and_size_is_a_clear_error(shipped: Path) -> None:
    with pytest.raises(SystemExit, match="no spsp-rt policy for food"):
        demo.pick_weights("spsp-rt", "food", 2)
    with pytest.raises(SystemExit, match="no transfer policy for food"):
        demo.pick_weights("transfer", "food", 6)


def test_the_recommended_methods_are_shipped_for_their_task() -> None:
    for task, method in demo.RECOMMENDED.items():
        files = list((ROOT / demo.SHIPPED).glob(f"{method}-{task}-*.safetensors"))
        assert files, method
        for path in files:  # named as the demo reads them
            assert parse_policy_name(path.stem)[:2] == (method, task), path.name


def test_policy_names_give_method_task_and_learners() -> None:
    assert parse_policy_name("spsp-rt-food-6") == ("spsp-rt", "food", 6)
    assert parse_policy_name("spsp-wolves-12-4") == ("spsp", "wolves", 12)
    for wrong in ("spsp-food-6-2", "spsp-wolves-6", "spsp-food-x", "food-6"):
        assert parse_policy_name(wrong) is None, wrong
