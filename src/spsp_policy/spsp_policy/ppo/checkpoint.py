"""Checkpoints, so one run may span several sessions and resume exactly: the same parameters,
optimizer, random streams and simulator state as an uninterrupted run. They are written only
between updates, where that state is consistent, and atomically.

A checkpoint is a plain dict of tensors, numbers and strings (torch.load's weights_only), so
its keys are the format: runs written by earlier versions must keep loading. Each shard's
simulator and streams are an entry of "shards"; rank 0 writes them all, so a run resumes on any
number of ranks that divides its shard count. A checkpoint from before shards holds its one
shard at the top level and no action stream: it resumes, but not bit for bit (shards.py).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import signal
import sys
import threading
from pathlib import Path
from typing import Any, Protocol

import torch

from spsp_policy.networks import SwarmPolicy
from spsp_policy.policy_io import config_path, save_policy
from spsp_policy.ppo.algorithm import RunningMeanStd
from spsp_policy.ppo.args import (
    CHECKPOINT,
    POLICY,
    RESUMABLE,
    SNAPSHOTS,
    Args,
    snapshot_name,
    task_record,
)
from spsp_policy.ppo.distributed import Dist
from spsp_policy.ppo.shards import Shard


class Run(Protocol):
    """What a checkpoint saves and restores of a run (train.Trainer): its arguments, network,
    optimizer, shards, reward scaling and counters."""

    args: Args
    dist: Dist
    device: torch.device
    net: SwarmPolicy
    optimizer: torch.optim.Optimizer
    shards: list[Shard]
    return_rms: RunningMeanStd
    update: int
    env_steps: int
    wall_seconds: float
    history: list[dict[str, float | None]]
    saved_update: int  # the update of the last checkpoint written or read

    @property
    def run_dir(self) -> Path: ...


def checkpoint_state(trainer: Run) -> dict[str, Any]:
    """Everything a resumed run needs to continue exactly where this one stands. Every rank
    calls it (each contributes its shards); only rank 0's copy is written."""
    shards = [
        state
        for rank in trainer.dist.gather([s.state() for s in trainer.shards])
        for state in rank
    ]
    state = {
        "args": dataclasses.asdict(trainer.args),
        "net": trainer.net.state_dict(),
        "optimizer": trainer.optimizer.state_dict(),
        "shards": shards,  # in shard order, whichever rank stepped them
        "torch_rng": torch.get_rng_state(),
        "return_rms": trainer.return_rms.state(),
        "update": trainer.update,
        "env_steps": trainer.env_steps,
        "wall_seconds": trainer.wall_seconds,
        "history": json.dumps(trainer.history),
    }
    if trainer.device.type == "cuda":
        state["cuda_rng"] = torch.cuda.get_rng_state(trainer.device)
    return state


class CheckpointWriteError(OSError):
    """A checkpoint could not be written (a full disk): the previous one stands."""


STAGING = ".staging"  # in run_dir: a checkpoint's files, written whole before any replaces one


def save_checkpoint(trainer: Run) -> None:
    """The checkpoint, the policy file and a snapshot when one is due, into run_dir, by rank 0
    (every rank calls it). All of them are written into run_dir/.staging first and only then
    moved into place, the checkpoint last: a full disk mid-write changes no file, and a crash
    mid-move leaves the previous checkpoint with, at worst, the policy and snapshot of the
    update after it, which the resumed run writes again. Otherwise a snapshot lost after its
    checkpoint was replaced would never be written again."""
    trainer.dist.check_replicas(trainer.net)
    state = checkpoint_state(trainer)
    if trainer.dist.main:
        run_dir = trainer.run_dir
        staging = run_dir / STAGING
        moves = []  # (staged, final), in the order they are moved
        try:
            shutil.rmtree(staging, ignore_errors=True)  # what an earlier crash left
            staging.mkdir(parents=True)
            every = trainer.args.snapshot_every
            if every and trainer.update % every == 0:
                name = snapshot_name(trainer.update)
                (run_dir / SNAPSHOTS).mkdir(exist_ok=True)
                moves += _policy_moves(
                    write_policy(trainer, f"{STAGING}/{name}"), run_dir / SNAPSHOTS / name
                )
            moves += _policy_moves(write_policy(trainer, f"{STAGING}/{POLICY}"), run_dir / POLICY)
            torch.save(state, staging / CHECKPOINT)
            moves.append((staging / CHECKPOINT, run_dir / CHECKPOINT))
            for staged, final in moves:
                staged.replace(final)
        except OSError as err:
            kept = (
                f"the previous checkpoint, at update {trainer.saved_update}, is intact"
                if trainer.saved_update
                else "the run has no checkpoint yet"
            )
            raise CheckpointWriteError(
                f"could not write a checkpoint to {run_dir} ({err}); {kept}"
            ) from err
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    trainer.dist.barrier()  # no rank runs on (or exits, and gets the others killed) before it
    trainer.saved_update = trainer.update


def _policy_moves(staged: Path, final: Path) -> list[tuple[Path, Path]]:
    """A staged policy file's two moves: its weights, then its config (as save_policy does)."""
    return [(staged, final), (config_path(staged), config_path(final))]


# the per-environment state of a checkpoint from before shards: one shard, at the top level
_ONE_SHARD_KEYS = ("env_state", "env_totals", "env_generator", "next_done", "discounted")


def saved_shards(path: Path) -> int | None:
    """The shard count of the checkpoint at `path` (1 for one from before shards); None when
    there is none."""
    if not path.is_file():
        return None
    state = torch.load(path, map_location="cpu", weights_only=True)
    return state["args"].get("shards", 1)


def load_checkpoint(trainer: Run, path: Path) -> None:
    """Continue from a checkpoint, refusing one written with other arguments (but RESUMABLE).
    A checkpoint resumes on any number of ranks that divides its shard count."""
    state = torch.load(path, map_location="cpu", weights_only=True)
    # fields added since the checkpoint was written read as their defaults (shards: 1)
    defaults = {**dataclasses.asdict(Args()), "shards": 1}
    saved = {**defaults, **state["args"]}
    saved_args = {k: v for k, v in saved.items() if k not in RESUMABLE}
    current = {k: v for k, v in dataclasses.asdict(trainer.args).items() if k not in RESUMABLE}
    if saved_args != current:
        changed = {k for k in current if saved_args.get(k) != current[k]}
        raise ValueError(f"{path}: was written with other arguments ({sorted(changed)})")
    trainer.net.load_state_dict(state["net"])
    trainer.optimizer.load_state_dict(state["optimizer"])
    shards = state.get("shards") or [{k: state[k] for k in _ONE_SHARD_KEYS}]
    for shard in trainer.shards:
        shard.load(shards[shard.index])
    torch.set_rng_state(state["torch_rng"])
    if "cuda_rng" in state and trainer.device.type == "cuda":
        torch.cuda.set_rng_state(state["cuda_rng"], trainer.device)
    trainer.return_rms.load({k: v.to(trainer.device) for k, v in state["return_rms"].items()})
    trainer.update, trainer.env_steps = state["update"], state["env_steps"]
    trainer.wall_seconds = state["wall_seconds"]
    trainer.history = json.loads(state["history"])
    trainer.saved_update = trainer.update


def write_policy(trainer: Run, name: Path | str = POLICY) -> Path:
    """The network as a policy file in run_dir, with the task and how it was trained."""
    args = trainer.args
    meta = {
        "task": task_record(args),
        "training": {
            "args": dataclasses.asdict(args),
            "env_steps": trainer.env_steps,
            "updates": trainer.update,
            "wall_seconds": round(trainer.wall_seconds, 1),
            "init_from": args.init_from,
        },
    }
    return save_policy(trainer.run_dir / name, trainer.net, meta)  # it makes the folder


class StopRequest:
    """SIGINT/SIGTERM ask the loop to stop after the current update; a second SIGINT aborts.

    Checkpoints are only written between updates, where the state is consistent, so a stop
    never costs more than the update in flight, and a resumed run continues exactly.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if not self.requested:  # a launched rank gets Ctrl-C and the launcher's SIGTERM
            message = "\nstopping after this update (Ctrl-C again to abort)"
            print(message, file=sys.stderr, flush=True)
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
