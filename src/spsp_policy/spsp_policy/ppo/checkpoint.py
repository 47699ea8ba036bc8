"""Checkpoints, so one run may span several sessions and resume exactly: the same parameters,
optimizer, random streams and simulator state as an uninterrupted run. They are written only
between updates, where that state is consistent, and atomically.

A checkpoint is a plain dict of tensors, numbers and strings (torch.load's weights_only), so
its keys are the format: runs written by earlier versions must keep loading.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from spsp_policy.policy_io import save_policy
from spsp_policy.ppo.args import CHECKPOINT, POLICY, RESUMABLE, Args, task_record

if TYPE_CHECKING:
    from spsp_policy.ppo.train import Trainer


def checkpoint_state(trainer: Trainer) -> dict[str, Any]:
    """Everything a resumed run needs to continue exactly where this one stands."""
    return {
        "args": dataclasses.asdict(trainer.args),
        "net": trainer.net.state_dict(),
        "optimizer": trainer.optimizer.state_dict(),
        "env_state": trainer.env.state.tensors(),
        "env_totals": {
            "reward": trainer.env.episode_reward,
            "captures": trainer.env.episode_captures,
        },
        "env_generator": trainer.env.generator.get_state(),
        "torch_rng": torch.get_rng_state(),
        "next_done": trainer.next_done,
        "return_rms": trainer.return_rms.state(),
        "discounted": trainer.discounted,
        "update": trainer.update,
        "env_steps": trainer.env_steps,
        "wall_seconds": trainer.wall_seconds,
        "history": json.dumps(trainer.history),
    }


def save_checkpoint(trainer: Trainer) -> None:
    """The checkpoint and the policy file, into run_dir. Atomic: a crash or a full disk
    mid-write leaves the previous checkpoint intact."""
    run_dir = trainer.run_dir
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / (CHECKPOINT + ".tmp")
    try:
        torch.save(checkpoint_state(trainer), tmp)
        tmp.replace(run_dir / CHECKPOINT)
        write_policy(trainer)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OSError(
            f"could not write a checkpoint to {run_dir} ({err}); the previous "
            f"checkpoint, at update {trainer.saved_update}, is intact"
        ) from err
    trainer.saved_update = trainer.update


def load_checkpoint(trainer: Trainer, path: Path) -> None:
    """Continue from a checkpoint, refusing one written with other arguments (but RESUMABLE)."""
    state = torch.load(path, map_location=trainer.device, weights_only=True)
    # fields added since the checkpoint was written read as their defaults
    defaults = dataclasses.asdict(Args())
    saved = {**defaults, **state["args"]}
    saved_args = {k: v for k, v in saved.items() if k not in RESUMABLE}
    current = {k: v for k, v in dataclasses.asdict(trainer.args).items() if k not in RESUMABLE}
    if saved_args != current:
        changed = {k for k in current if saved_args.get(k) != current[k]}
        raise ValueError(f"{path}: was written with other arguments ({sorted(changed)})")
    trainer.net.load_state_dict(state["net"])
    trainer.optimizer.load_state_dict(state["optimizer"])
    for name, value in state["env_state"].items():
        setattr(trainer.env.state, name, value)
    trainer.env.episode_reward = state["env_totals"]["reward"]
    trainer.env.episode_captures = state["env_totals"]["captures"]
    trainer.env.generator.set_state(state["env_generator"])
    torch.set_rng_state(state["torch_rng"])
    trainer.next_done = state["next_done"]
    trainer.return_rms.load(state["return_rms"])
    trainer.discounted = state["discounted"]
    trainer.update, trainer.env_steps = state["update"], state["env_steps"]
    trainer.wall_seconds = state["wall_seconds"]
    trainer.history = json.loads(state["history"])
    trainer.next_obs = trainer.env.observe()
    trainer.saved_update = trainer.update


def write_policy(trainer: Trainer) -> Path:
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
    return save_policy(trainer.run_dir / POLICY, trainer.net, meta)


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
        self.requested = True
        print("\nstopping after this update (Ctrl-C again to abort)", file=sys.stderr, flush=True)

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
