"""A node's live `weights` without ROS (`spsp_policy.live_weights.LiveWeights`): a file offered
at run time is loaded and checked at once, refused with the reason when it cannot replace the
running policy (which runs on untouched), and otherwise swapped in at the next tick start, once
set; the role the weights drive comes from the `role` parameter or the file's task."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from spsp_policy.live_weights import LiveWeights, Refusal, learner_role
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import load_policy, save_policy
from spsp_sim import constants as C

HIDDEN = 16


def policy(tmp_path: Path, name: str, method: str = "spsp", task: str = "food") -> str:
    """An untrained policy file of `method`, trained (its record says) on `task`."""
    torch.manual_seed(3)
    net = build_network(NetworkConfig(method=method, hidden=HIDDEN))
    return str(save_policy(tmp_path / f"{name}.safetensors", net, {"task": {"name": task}}))


class Ticks:
    """The tick whose rounds the node is in (None: between ticks)."""

    def __init__(self) -> None:
        self.tick: int | None = None

    def __call__(self) -> int | None:
        return self.tick


def live(path: str, role: str = "", ticks: Ticks | None = None) -> LiveWeights:
    net, record = load_policy(path)
    return LiveWeights(path, net, record, role, ticks or Ticks())


# --- the role the weights drive ------------------------------------------------------------


def test_the_role_is_the_parameter_or_the_task_of_the_weights() -> None:
    assert learner_role({"task": {"name": "food"}}, "") == C.ROLE_SHEEP
    assert learner_role({"task": {"name": "wolves"}}, "") == C.ROLE_WOLF
    assert learner_role({}, "") == C.ROLE_SHEEP
    assert learner_role({"task": {"name": "food"}}, "wolf") == C.ROLE_WOLF
    assert learner_role({"task": {"name": "wolves"}}, "sheep") == C.ROLE_SHEEP
    with pytest.raises(ValueError, match=r"role must be one of \['sheep', 'wolf'\], not 'cow'"):
        learner_role({"task": {"name": "food"}}, "cow")


# --- a good file ---------------------------------------------------------------------------


def test_a_checked_and_set_file_runs_from_the_next_tick_start(tmp_path: Path) -> None:
    old, new = policy(tmp_path, "old"), policy(tmp_path, "new")
    weights = live(old)
    assert weights.check(new) is None
    assert weights.take() is None  # checked, not yet set: nothing to swap
    line = weights.accept([new])
    assert line == (
        f"weights {new} accepted (spsp): it runs from the next tick, in place of spsp from {old}"
    )
    assert weights.running() == f"spsp from {old}"  # until the tick start
    swap = weights.take()
    assert swap is not None and swap.path == new
    assert swap.line == f"now running spsp from {new} (was spsp from {old})"
    assert weights.running() == f"spsp from {new}" and weights.net is swap.net
    assert weights.take() is None  # swapped once


def test_a_file_set_in_a_tick_s_rounds_says_that_tick_finishes_first(tmp_path: Path) -> None:
    old, new = policy(tmp_path, "old"), policy(tmp_path, "new")
    ticks = Ticks()
    weights = live(old, ticks=ticks)
    assert weights.check(new) is None
    ticks.tick = 7
    assert weights.accept([new]) == (
        f"weights {new} accepted (spsp): it runs from the next tick, in place of spsp from "
        f"{old} (which finishes tick 7 first)"
    )


def test_only_the_checked_file_set_is_accepted_and_a_newer_one_replaces_it(
    tmp_path: Path,
) -> None:
    old, a, b = policy(tmp_path, "old"), policy(tmp_path, "a"), policy(tmp_path, "b")
    weights = live(old)
    assert weights.accept([a]) is None  # never checked
    assert weights.check(a) is None
    assert weights.accept([b]) is None  # another value was set
    assert weights.accept([a]) is not None
    assert weights.check(b) is None and weights.accept([b]) is not None  # before the tick
    swap = weights.take()
    assert swap is not None and swap.path == b
    assert swap.line == f"now running spsp from {b} (was spsp from {old})"


def test_a_swap_to_another_exchange_says_the_robots_cannot_use_each_other_s_vectors(
    tmp_path: Path,
) -> None:
    old, new = policy(tmp_path, "spsp"), policy(tmp_path, "transfer", method="transfer")
    weights = live(old)
    assert weights.check(new) is None and weights.accept([new]) is not None
    swap = weights.take()
    assert swap is not None
    assert swap.line == (
        f"now running transfer from {new} (was spsp from {old}); it exchanges 16 values in 3 "
        "rounds, the old one 16 in 1: robots still on the old policy and this one cannot use "
        "each other's vectors until every robot is set"
    )


# --- files it refuses ----------------------------------------------------------------------


def refused(weights: LiveWeights, value: object) -> Refusal:
    refusal = weights.check(value)
    assert refusal is not None, value
    assert refusal.warning == (
        f"weights {value} refused: {refusal.reason}; {weights.running()} runs on"
    )
    return refusal


def test_files_it_cannot_run_are_refused_with_the_reason_and_the_old_policy_runs_on(
    tmp_path: Path,
) -> None:
    old = policy(tmp_path, "old")
    wolves = policy(tmp_path, "wolves", task="wolves")
    (tmp_path / "garbage.safetensors").write_bytes(b"not a safetensors file")
    (tmp_path / "garbage.json").write_text(Path(old).with_suffix(".json").read_text())
    (tmp_path / "no_config.safetensors").write_bytes(Path(old).read_bytes())
    record = json.loads(Path(old).with_suffix(".json").read_text())
    (tmp_path / "odd.safetensors").write_bytes(Path(old).read_bytes())
    (tmp_path / "odd.json").write_text(json.dumps({**record, "task": "food"}))
    weights = live(old)
    net = weights.net
    reasons = {
        str(tmp_path / "missing.safetensors"): f"{tmp_path}/missing.safetensors: no such weights "
        "file",
        wolves: f"{wolves} was trained on the wolves task; this node runs a food policy for "
        "sheep robots",
        "": "weights is empty: give a .safetensors policy",
        str(tmp_path / "no_config.safetensors"): "its config no_config.json is missing beside it",
        str(tmp_path / "garbage.safetensors"): "garbage.safetensors: not a readable safetensors "
        "file",
        # not a PolicyFileError: whatever the cause, the robot refuses it and says what it was
        str(tmp_path / "odd.safetensors"): f"{tmp_path}/odd.safetensors: cannot be loaded "
        "(AttributeError: 'str' object has no attribute 'get')",
    }
    for value, reason in reasons.items():
        assert reason in refused(weights, value).reason, value
        assert weights.accept([value]) is None and weights.take() is None
    assert weights.running() == f"spsp from {old}" and weights.net is net


def test_a_refused_file_forgets_the_one_checked_before_it(tmp_path: Path) -> None:
    old, good = policy(tmp_path, "old"), policy(tmp_path, "good")
    weights = live(old)
    assert weights.check(good) is None
    refused(weights, str(tmp_path / "missing.safetensors"))
    assert weights.accept([good]) is None and weights.take() is None


# --- readied before its first tick ----------------------------------------------------------


def test_a_checked_file_is_readied_once_and_one_that_cannot_run_here_is_refused(
    tmp_path: Path,
) -> None:
    """`prepare` (a policy node: the new encoder's trace for the last states) runs inside the
    check, not in the first tick; what fails there refuses the file, the old one running on."""
    old, new = policy(tmp_path, "old"), policy(tmp_path, "new")
    readied = []
    net, record = load_policy(old)
    weights = LiveWeights(old, net, record, "", Ticks(), readied.append)
    assert weights.check(new) is None
    assert [n.config.method for n in readied] == ["spsp"] and readied[0] is weights.checked.net

    def cannot(net) -> None:
        raise ValueError("observations with 24 slots for a network with neighbours_k = 8")

    weights = LiveWeights(old, net, record, "", Ticks(), cannot)
    refusal = weights.check(new)
    assert isinstance(refusal, Refusal) and "neighbours_k = 8" in refusal.reason
    assert weights.checked is None and weights.take() is None


def test_prepare_traces_the_encoder_for_the_states_layout() -> None:
    from spsp_policy.deployment import RobotBrain
    from spsp_sim.tasks import make_task

    torch.manual_seed(0)
    net = build_network(NetworkConfig(method="spsp", hidden=HIDDEN))
    state = make_task("food", 5).sample(1, torch.Generator().manual_seed(0))
    brain = RobotBrain(net, 2, C.ROLE_SHEEP)
    assert brain.encoder.traced_layouts == 0
    brain.prepare(state, list(range(state.pos.shape[1])))
    assert brain.encoder.traced_layouts == 1
    assert brain.memory.commands == []  # nothing else changed
