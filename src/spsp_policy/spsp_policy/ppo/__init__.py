"""PPO for swarm policies (SPSP or TRANSFER) on the batched simulator.

In the manner of CleanRL's ppo.py: a dataclass of arguments, a rollout of plain tensors, GAE,
clipped surrogate, one loop. Every agent shares one network; each agent's reward, value and
advantage are its own. The total loss is eq. (5) of the paper:

    L = 0.5 L_V + 1 L_pi - 0.01 H + 0.01 L_ds

Runs checkpoint at update boundaries and resume exactly (same parameters, optimizer, RNG and
simulator state), so one run may span several sessions. `--init-from` starts from earlier
weights: the curriculum by model reload (food n = 3 -> 6 -> 12 ..., wolves (3, 1) -> (6, 2) ...).

    python -m spsp_policy.ppo --method spsp --task food --n-agents 3 --run-dir runs/spsp-food-3
    python -m spsp_policy.ppo --resume runs/spsp-food-3     # continue it, in a later session

Several processes train one run data-parallel, each stepping its shards of the environments
(the same results on any number of ranks that divides the shard count):

    python -m spsp_policy.ppo ...                        # 2 ranks on a 2-core machine
    torchrun --nproc-per-node 4 -m spsp_policy.ppo ...   # 4 ranks (several nodes: --nnodes)

Modules, each importing only those before it: args (Args and the command line), algorithm
(GAE and the loss as pure functions), distributed (ranks, the launcher), rollout (the rollout's
tensors), shards (the environments' slices and the global normalizers), checkpoint (save, load,
stop on a signal), train (Trainer, whose `train_one_update` reads one update top to bottom, and
the loop). Sampling actions is spsp_policy.actions', beside the networks.
"""

from spsp_policy.actions import log_prob_entropy, sample_actions
from spsp_policy.ppo.algorithm import PPOLoss, RunningMeanStd, gae, masked_mean, ppo_loss
from spsp_policy.ppo.args import (
    CHECKPOINT,
    POLICY,
    Args,
    build_parser,
    make_task,
    parse_args,
    resume_args,
    task_record,
)
from spsp_policy.ppo.checkpoint import load_checkpoint, save_checkpoint
from spsp_policy.ppo.distributed import Dist, launch
from spsp_policy.ppo.rollout import Rollout
from spsp_policy.ppo.shards import Shard
from spsp_policy.ppo.train import Trainer, main, train

__all__ = [
    "CHECKPOINT",
    "POLICY",
    "Args",
    "Dist",
    "PPOLoss",
    "Rollout",
    "RunningMeanStd",
    "Shard",
    "Trainer",
    "build_parser",
    "gae",
    "launch",
    "load_checkpoint",
    "log_prob_entropy",
    "main",
    "make_task",
    "masked_mean",
    "parse_args",
    "ppo_loss",
    "resume_args",
    "sample_actions",
    "save_checkpoint",
    "task_record",
    "train",
]
