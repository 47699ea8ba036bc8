"""PPO: a short run beats a random policy, checkpoints resume exactly, bad files are refused."""

from __future__ import annotations

import errno
import json
import os
import stat
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import save_file
from training_runs import straight_and_resumed

from spsp_policy.evaluate import EvalSpec, run_episodes
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import PolicyFileError, load_policy, save_policy
from spsp_policy.ppo import Args, Trainer, checkpoint, parse_args, train
from spsp_policy.ppo.checkpoint import CheckpointWriteError
from spsp_policy.ppo.train import main
from spsp_sim import runtime

TINY = Args(
    method="transfer",
    task="food",
    n_agents=2,
    hidden=16,
    num_envs=8,
    num_steps=16,
    num_minibatches=2,
    update_epochs=2,
    progress=False,
    tensorboard=False,
    checkpoint_every=1,
)


def mean_episode_reward(net, seed: int = 7) -> float:
    spec = EvalSpec(task="food", n_agents=1, episodes=40, num_envs=20, seed=seed)
    episodes = run_episodes(net, spec)
    return sum(e.reward for e in episodes) / len(episodes)


@pytest.mark.slow  # a real training, some 15 s
def test_short_training_beats_a_random_policy(tmp_path: Path) -> None:
    # one sheep, one food: learnable in a few dozen updates
    args = replace(
        TINY,
        n_agents=1,
        hidden=32,
        num_envs=16,
        num_steps=64,
        num_minibatches=4,
        update_epochs=4,
        learning_rate=1e-3,
        anneal_lr=False,
        total_env_steps=48 * 16 * 64,
        run_dir=str(tmp_path),
    )
    torch.manual_seed(args.seed)
    random_net = build_network(NetworkConfig(method="transfer", hidden=32)).eval()
    trainer = train(args)
    trained = mean_episode_reward(trainer.net.eval())
    untrained = mean_episode_reward(random_net)
    # the shaped reward is -(distance to the food) per step: a policy that heads for the food
    # earns several times more than one that wanders
    assert trained > 0.5 * untrained, (trained, untrained)


def test_snapshots_are_kept_and_survive_a_resume(tmp_path: Path) -> None:
    args = replace(TINY, total_env_steps=6 * 8 * 16, snapshot_every=2, run_dir=str(tmp_path))
    first = train(replace(args, stop_after_updates=3))
    snapshots = tmp_path / "snapshots"
    assert sorted(p.name for p in snapshots.glob("*.safetensors")) == ["policy-u00002.safetensors"]
    net2, record2 = load_policy(snapshots / "policy-u00002.safetensors")
    assert record2["training"]["updates"] == 2 and first.update == 3
    resumed = train(parse_args(["--resume", str(tmp_path)]))
    assert resumed.update == 6
    names = sorted(p.name for p in snapshots.glob("*.safetensors"))
    assert names == [f"policy-u0000{u}.safetensors" for u in (2, 4, 6)]
    # the earlier snapshot is untouched, and the last one is the run's final policy
    again, _ = load_policy(snapshots / "policy-u00002.safetensors")
    final, _ = load_policy(snapshots / "policy-u00006.safetensors")
    for name, value in net2.state_dict().items():
        assert torch.equal(value, again.state_dict()[name])
        assert torch.equal(final.state_dict()[name], resumed.net.state_dict()[name])
    assert any(not torch.equal(v, final.state_dict()[k]) for k, v in net2.state_dict().items())


def _run_files(run_dir: Path) -> dict[str, bytes]:
    return {
        p.relative_to(run_dir).as_posix(): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("failing", ["snapshot", "policy", "checkpoint"])
def test_a_full_disk_at_a_checkpoint_loses_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, failing: str
) -> None:
    # update 2 writes a checkpoint, the policy and a snapshot: the disk fills in one of them
    args = replace(TINY, total_env_steps=4 * 8 * 16, snapshot_every=2, run_dir=str(tmp_path))
    train(replace(args, stop_after_updates=1))
    before = _run_files(tmp_path)

    def full_after(write: Callable[..., Any]) -> Callable[..., Any]:
        def write_then_fail(*args: Any) -> Any:  # the bytes went out, then the disk was full
            write(*args)
            raise OSError(errno.ENOSPC, "No space left on device")

        return write_then_fail

    if failing == "checkpoint":
        monkeypatch.setattr(checkpoint.torch, "save", full_after(torch.save))
    else:
        real = checkpoint.save_policy

        def save_policy(path: Path, *rest: Any) -> Path:
            snapshot = path.name.startswith("policy-u")
            return (full_after(real) if snapshot == (failing == "snapshot") else real)(path, *rest)

        monkeypatch.setattr(checkpoint, "save_policy", save_policy)
    # the command says so in one line and exits 1
    with pytest.raises(
        SystemExit,
        match=r"^error: could not write a checkpoint to .*No space "
        r"left.*the previous checkpoint, at update 1, is intact$",
    ):
        main(["--resume", str(tmp_path), "--ranks", "1"])
    assert _run_files(tmp_path) == before  # nothing replaced, nothing left behind
    monkeypatch.undo()
    assert train(args).update == 4  # it resumes from update 1, and writes update 2's snapshot
    assert sorted(p.name for p in (tmp_path / "snapshots").glob("*.safetensors")) == [
        "policy-u00002.safetensors",
        "policy-u00004.safetensors",
    ]


def test_a_first_checkpoint_lost_to_a_full_disk_says_there_is_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full_disk(*_: Any) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoint.torch, "save", full_disk)
    with pytest.raises(CheckpointWriteError, match="the run has no checkpoint yet"):
        train(replace(TINY, total_env_steps=8 * 16, run_dir=str(tmp_path)))
    assert not list(tmp_path.iterdir())


def test_a_run_folder_that_cannot_be_made_is_said_before_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_update(_: Trainer) -> None:
        raise AssertionError("trained an update with nowhere to save it")

    monkeypatch.setattr(Trainer, "train_one_update", no_update)
    (tmp_path / "run").write_text("a file where the run's folder should be")
    tiny = [
        "--method",
        "transfer",
        "--task",
        "food",
        "--n-agents",
        "2",
        "--hidden",
        "16",
        "--num-envs",
        "8",
        "--num-steps",
        "16",
        "--ranks",
        "1",
    ]
    with pytest.raises(SystemExit, match=r"^error: cannot make the run folder .*Not a directory"):
        main([*tiny, "--run-dir", str(tmp_path / "run" / "sub")])


def test_snapshot_every_must_fall_on_checkpoints() -> None:
    with pytest.raises(ValueError, match="multiple of checkpoint_every"):
        replace(TINY, checkpoint_every=5, snapshot_every=7)


@pytest.mark.parametrize("method", ["spsp", "transfer"])
def test_resume_from_checkpoint_is_exact(tmp_path: Path, method: str) -> None:
    args = replace(TINY, method=method, total_env_steps=4 * 8 * 16)
    straight = train(replace(args, run_dir=str(tmp_path / "straight")))
    split_dir = str(tmp_path / "split")
    first = train(replace(args, run_dir=split_dir, stop_after_updates=2))
    assert first.update == 2
    resumed = train(replace(args, run_dir=split_dir))
    assert resumed.update == 4
    resumed_state = resumed.net.state_dict()
    for name, value in straight.net.state_dict().items():
        assert torch.equal(value, resumed_state[name]), name
    timing = {"env_steps_per_s", "wall_seconds"}

    def untimed(history: list[dict]) -> list[dict]:
        return [{k: v for k, v in h.items() if k not in timing} for h in history]

    assert untimed(straight.history) == untimed(resumed.history)


def test_curriculum_ramps_to_the_real_task_and_resumes_exactly(tmp_path: Path) -> None:
    args = replace(
        TINY,
        task="wolves",
        n_agents=2,
        total_env_steps=4 * 8 * 16,
        collision_penalty_start=0.0,
        prey_accel_start=0.2,
        curriculum_env_steps=2 * 8 * 16,
    )
    straight, _ = straight_and_resumed(args, tmp_path)
    ramp = [(h["collision_penalty"], h["prey_accel_scale"]) for h in straight.history]
    assert ramp == [(0.0, 0.2), (0.5, 0.6), (1.0, 1.0), (1.0, 1.0)]


@pytest.mark.parametrize(
    "bad, message",
    [
        (dict(collision_penalty_start=-0.1), "collision_penalty_start must lie in"),
        (dict(task="wolves", prey_accel_start=1.5), "prey_accel_start must lie in"),
        (dict(curriculum_env_steps=-1), "curriculum_env_steps must be"),
        (dict(prey_accel_start=0.0), "wolves task only"),
    ],
)
def test_bad_curriculum_arguments_are_refused(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        replace(TINY, **bad)


def test_checkpoint_from_before_a_new_argument_resumes_with_its_default(tmp_path: Path) -> None:
    args = replace(TINY, total_env_steps=2 * 8 * 16, run_dir=str(tmp_path))
    train(replace(args, stop_after_updates=1))
    path = tmp_path / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    del state["args"]["curriculum_env_steps"]  # as a checkpoint written before it existed
    torch.save(state, path)
    assert train(args).update == 2


def test_a_moved_run_resumes(tmp_path: Path) -> None:
    args = replace(TINY, total_env_steps=2 * 8 * 16)
    train(replace(args, run_dir=str(tmp_path / "here"), stop_after_updates=1))
    (tmp_path / "here").rename(tmp_path / "there")
    assert train(replace(args, run_dir=str(tmp_path / "there"))).update == 2


def test_resume_refuses_changed_arguments(tmp_path: Path) -> None:
    train(replace(TINY, total_env_steps=8 * 16, run_dir=str(tmp_path)))
    with pytest.raises(ValueError, match="other arguments"):
        train(replace(TINY, total_env_steps=8 * 16, run_dir=str(tmp_path), gamma=0.9))


def _saved(tmp_path: Path) -> Path:
    net = build_network(NetworkConfig(method="spsp", hidden=16))
    return save_policy(tmp_path / "p.safetensors", net, {"task": {"name": "food", "n_agents": 3}})


def test_policy_file_round_trip(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    net, record = load_policy(path, expect_method="spsp", expect_task="food")
    assert record["network"]["hidden"] == 16 and not net.training


def test_a_saved_policy_gets_the_umasks_mode(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        path = _saved(tmp_path)
    finally:
        os.umask(old)
    for file in (path, path.with_suffix(".json")):
        assert stat.S_IMODE(file.stat().st_mode) == 0o644, file


def test_a_runs_policy_files_get_the_umasks_mode(tmp_path: Path) -> None:
    # a robot's node may run as another user than the trainer: group and others can read
    args = replace(TINY, total_env_steps=2 * 8 * 16, snapshot_every=2, run_dir=str(tmp_path))
    old = os.umask(0o022)
    try:
        train(args)
    finally:
        os.umask(old)
    files = [*tmp_path.glob("policy.*"), *(tmp_path / "snapshots").iterdir()]
    assert len(files) == 4
    for file in files:
        assert stat.S_IMODE(file.stat().st_mode) == 0o644, file


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: p.unlink(), "no such weights file"),
        (lambda p: p.with_suffix(".json").unlink(), "config p.json is missing"),
        (lambda p: p.write_bytes(b"not a safetensors file"), "not a readable safetensors"),
        (lambda p: p.with_suffix(".json").write_text("{"), "not valid JSON"),
        (
            lambda p: p.with_suffix(".json").write_text(json.dumps({"format": "other/9"})),
            "format is 'other/9'",
        ),
        (
            lambda p: save_file({"x": torch.zeros(2)}, str(p)),
            "tensors do not fit a spsp network",
        ),
    ],
)
def test_bad_policy_files_are_refused(tmp_path: Path, damage, message: str) -> None:
    path = _saved(tmp_path)
    damage(path)
    with pytest.raises(PolicyFileError, match=message):
        load_policy(path)


def test_wrong_shape_and_nan_weights_are_refused(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    record = json.loads(path.with_suffix(".json").read_text())
    record["network"]["hidden"] = 32  # config no longer matches the tensors
    path.with_suffix(".json").write_text(json.dumps(record))
    with pytest.raises(PolicyFileError, match="has shape"):
        load_policy(path)
    path = _saved(tmp_path)
    net = build_network(NetworkConfig(method="spsp", hidden=16))
    tensors = {k: v.clone() for k, v in net.state_dict().items()}
    tensors["actor.weight"][0, 0] = float("nan")
    save_file(tensors, str(path))
    with pytest.raises(PolicyFileError, match="NaN"):
        load_policy(path)


def test_wrong_method_or_task_is_refused(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    with pytest.raises(PolicyFileError, match="not transfer"):
        load_policy(path, expect_method="transfer")
    with pytest.raises(PolicyFileError, match="not 'wolves'"):
        load_policy(path, expect_task="wolves")


def test_resume_flag_reads_the_runs_own_arguments(tmp_path: Path) -> None:
    from spsp_policy.ppo import main, resume_args

    args = replace(TINY, total_env_steps=3 * 8 * 16, run_dir=str(tmp_path), gamma=0.95)
    train(replace(args, stop_after_updates=1))
    assert resume_args(tmp_path).gamma == 0.95
    main(["--resume", str(tmp_path)])
    assert resume_args(tmp_path).stop_after_updates == 0
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert state["update"] == 3


@pytest.mark.parametrize(
    ("cpuinfo", "native"),
    [
        ("flags\t\t: fpu sse4_2 avx avx2 fma", False),  # an AMD EPYC: emulated bf16, 5.5x slower
        ("flags\t\t: fpu avx2 avx512f avx512_bf16", True),
        ("flags\t\t: fpu avx512f amx_bf16 amx_tile", True),  # a Xeon with AMX
        ("Features\t: fp asimd sve bf16", True),  # Arm
    ],
)
def test_bf16_autocast_only_where_the_cpu_multiplies_bf16(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, cpuinfo: str, native: bool
) -> None:
    monkeypatch.setattr(runtime, "cpu_flags", lambda: cpuinfo)
    trainer = Trainer(replace(TINY, run_dir=str(tmp_path)))
    assert trainer.bf16 is native
    with trainer.autocast():
        out = torch.nn.Linear(4, 4)(torch.ones(2, 4))
    assert out.dtype == (torch.bfloat16 if native else torch.float32)
    assert Trainer(replace(TINY, bf16=False, run_dir=str(tmp_path))).bf16 is False
