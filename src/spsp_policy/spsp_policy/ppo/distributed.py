"""Data-parallel training: the ranks of one run, and the launcher that starts them.

Every rank holds the same network and optimizer and steps its own shards of the environments
(shards.py); per minibatch the ranks sum their gradients (one all_reduce) and take the same
optimizer step, so their parameters stay identical. torch.distributed with gloo on CPU and
NCCL on CUDA. Started by `torchrun`, or by `python -m spsp_policy.ppo` itself, which spawns
`--ranks` local processes (default: both cores of these 2-core machines) when not under
torchrun. One rank per core, one thread each: an intra-op thread pool stalls whenever another
process holds a core (runtime.py), while a rank that waits for another at a collective blocks
(docs/training.md has the timings).
"""

from __future__ import annotations

import os
import signal
import socket
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any, NoReturn

import torch
import torch.distributed as td
import torch.multiprocessing as mp
from torch import Tensor, nn

from spsp_policy.ppo.args import Args


@dataclass(frozen=True)
class Dist:
    """This process's place in the run: rank `rank` of `world` (0 of 1 without a process
    group). The collectives are no-ops for a single process."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @classmethod
    def from_environment(cls, device: str) -> Dist:
        """The run's process group, joined from torchrun's variables (WORLD_SIZE, RANK, ...)."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world == 1:
            return cls()
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if not td.is_initialized():
            if torch.device(device).type == "cuda":
                torch.cuda.set_device(local_rank)
                td.init_process_group("nccl")
            else:
                td.init_process_group("gloo")
        return cls(td.get_rank(), td.get_world_size(), local_rank)

    @property
    def main(self) -> bool:
        """Rank 0: it alone writes checkpoints, logs and the progress bar."""
        return self.rank == 0

    def device(self, name: str) -> torch.device:
        """The rank's device: `cuda` means cuda:LOCAL_RANK under torchrun."""
        device = torch.device(name)
        if device.type == "cuda" and device.index is None and self.world > 1:
            return torch.device("cuda", self.local_rank)
        return device

    def all_reduce(self, x: Tensor) -> Tensor:
        """Sum over the ranks, in place."""
        if self.world > 1:
            td.all_reduce(x)
        return x

    def any(self, flag: bool, device: torch.device) -> bool:
        """True on every rank when it is True on one (a stop signal that reached one rank)."""
        return bool(self.all_reduce(torch.tensor([float(flag)], device=device)).item())

    def barrier(self) -> None:
        if self.world > 1:
            td.barrier()

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's `obj`, in rank order, on every rank."""
        if self.world == 1:
            return [obj]
        out: list[Any] = [None] * self.world
        td.all_gather_object(out, obj)
        return out

    def all_reduce_grads(self, params: Iterable[nn.Parameter], extra: Tensor) -> None:
        """Sum the gradients and `extra` (a few loss terms) over the ranks, in one all_reduce.

        A rank with no samples in a minibatch has no gradients: it adds zeros. A parameter that
        no rank gave a gradient keeps None, so that Adam skips it as in a single process.
        """
        if self.world == 1:
            return
        params = list(params)
        has = [p.grad is not None for p in params]
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flags = torch.tensor(has, dtype=extra.dtype, device=extra.device)
        flat = self.all_reduce(torch.cat([g.reshape(-1) for g in grads] + [extra, flags]))
        offset = 0
        for p, flag in zip(params, flat[-len(params) :].tolist(), strict=True):
            chunk = flat[offset : offset + p.numel()].view_as(p)
            offset += p.numel()
            if flag:
                p.grad = chunk
        extra.copy_(flat[offset : offset + extra.numel()])

    def check_replicas(self, net: nn.Module) -> None:
        """Refuse to go on when a rank's parameters differ from rank 0's (a rank-dependent
        stream or reduction slipped in): the checkpoint rank 0 writes would hold only its own."""
        if self.world == 1:
            return
        flat = torch.cat([p.detach().reshape(-1) for p in net.parameters()])
        reference = flat.clone()
        td.broadcast(reference, src=0)
        if not torch.equal(flat, reference):
            diff = (flat - reference).abs().max().item()
            raise RuntimeError(f"rank {self.rank}: parameters differ from rank 0's by {diff:g}")


def under_torchrun() -> bool:
    return "TORCHELASTIC_RUN_ID" in os.environ or int(os.environ.get("WORLD_SIZE", "1")) > 1


def with_shards(args: Args, world: int, saved: int | None) -> Args:
    """args with its shard count resolved (given, else the checkpoint's, else one per rank) and
    checked against the ranks."""
    shards = args.shards or saved or world
    if shards % world:
        raise ValueError(
            f"{shards} shards cannot be split over {world} ranks: use a number of ranks that "
            f"divides {shards} (a run keeps the shard count it started with)"
        )
    return replace(args, shards=shards)


def auto_ranks(args: Args, saved: int | None, cores: int | None = None) -> int:
    """--ranks, or by default one rank per core (at most 2) on cpu, one on cuda; fewer where
    they would not divide the shards or the environments."""
    if args.ranks:
        return args.ranks
    if torch.device(args.device).type != "cpu":
        return 1
    cores = cores if cores is not None else len(os.sched_getaffinity(0))
    shards = args.shards or saved
    ranks = max(1, min(2, cores // max(1, args.threads)))
    while ranks > 1 and ((shards and shards % ranks) or args.num_envs % ranks):
        ranks -= 1
    return ranks


def launch(args: Args, ranks: int, train: Callable[[Args], object]) -> None:
    """`train(args)` on `ranks` local processes, as `torchrun --standalone --nproc-per-node`
    would run it (the trainer passes itself: this module is below it).

    Ctrl-C reaches every rank from the terminal; the ranks agree to stop after the update in
    flight and rank 0 checkpoints. SIGTERM or SIGINT sent to this process alone is passed on as
    SIGTERM (a stop, never the second Ctrl-C that aborts).
    """
    port = _free_port()
    context = mp.start_processes(
        _worker, args=(train, args, ranks, port), nprocs=ranks, join=False, start_method="spawn"
    )

    def forward(signum: int, frame: Any) -> None:
        for process in context.processes:
            if process.is_alive() and process.pid is not None:
                os.kill(process.pid, signal.SIGTERM)

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not context.join():
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def end_rank() -> NoReturn:
    """Exit a rank's process after its run went well, skipping the interpreter's finalization.

    Gloo's worker threads hold on to their last collectives (and so to tensors) until the
    process group is freed, which a normal exit leaves to finalization's garbage collection;
    freeing those tensors then needs the GIL, which finalization no longer hands out, and the
    process aborts (SIGABRT) after the checkpoint is written.
    """
    if td.is_initialized():
        td.destroy_process_group()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _worker(rank: int, train: Callable[[Args], object], args: Args, world: int, port: int) -> None:
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_WORLD_SIZE=str(world),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    train(args)
    end_rank()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
