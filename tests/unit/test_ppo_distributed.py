"""Data-parallel PPO: 2 ranks train exactly what 1 rank does with the same shards, a 2-rank
checkpoint resumes on 1 rank, and a run of one shard is the same path with S = 1.

The 2-rank runs are real: `torchrun --standalone` (and the package's own launcher, `--ranks 2`)
in subprocesses, on gloo, one thread per rank.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from torch.testing import assert_close

from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.ppo import Args, RunningMeanStd, ppo_loss, resume_args, train
from spsp_policy.ppo.distributed import auto_ranks, with_shards
from spsp_policy.ppo.shards import (
    MinibatchNorms,
    forward_encoded,
    moment_sums,
    normalizer_terms,
    semantic_part,
    stream_seed,
)
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.tasks import make_task

# one worker runs the whole file under `pytest -n`: its tests share module fixtures (two-rank runs)
pytestmark = pytest.mark.xdist_group("test_ppo_distributed")

TINY = Args(
    method="transfer",
    task="food",
    n_agents=2,
    hidden=16,
    num_envs=4,
    num_steps=8,
    num_minibatches=2,
    update_epochs=2,
    total_env_steps=2 * 4 * 8,
    progress=False,
    tensorboard=False,
    checkpoint_every=1,
)
TIMEOUT = 300  # seconds for one multi-process run (about 10 s on an idle 2-core machine)


def flags(args: Args) -> list[str]:
    """The command line of `args` (the fields that differ from the defaults)."""
    out = []
    for f in dataclasses.fields(Args):
        value = getattr(args, f.name)
        if value != f.default:
            text = str(value).lower() if isinstance(value, bool) else str(value)
            words = [str(x) for x in value] if isinstance(value, tuple) else [text]
            out += ["--" + f.name.replace("_", "-"), *words]
    return out


def run(command: list[str]) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("WORLD_SIZE", None)
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]


def torchrun(args: Args, ranks: int = 2) -> None:
    # torchrun's logs beside the run, not in a torchelastic_* folder left in /tmp
    logs = Path(args.run_dir).with_name(Path(args.run_dir).name + "-torchrun-logs")
    module = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--log-dir={logs}"]
    run([*module, "--nproc-per-node", str(ranks), "-m", "spsp_policy.ppo", *flags(args)])


def checkpoint(run_dir: Path | str) -> dict:
    return torch.load(Path(run_dir) / "checkpoint.pt", weights_only=True)


def assert_same_run(got: dict, expected: dict) -> None:
    """Same parameters and simulator state, to float tolerance (they are in fact equal)."""
    assert got["update"] == expected["update"]
    for name, value in expected["net"].items():
        assert_close(got["net"][name], value, rtol=1e-5, atol=1e-6, msg=name)
    assert len(got["shards"]) == len(expected["shards"])
    for a, b in zip(got["shards"], expected["shards"], strict=True):
        assert_close(a["env_state"]["pos"], b["env_state"]["pos"], rtol=1e-5, atol=1e-6)
        assert torch.equal(a["env_generator"], b["env_generator"])
        assert torch.equal(a["sampler"], b["sampler"])
    assert_close(got["return_rms"]["var"], expected["return_rms"]["var"])


# (a) ------------------------------------------------------------------------------------------
@pytest.mark.slow  # two torchrun ranks: process start-up, gloo
def test_two_ranks_train_what_one_rank_does(tmp_path: Path) -> None:
    """TRANSFER on wolves: 2 shards on 2 ranks (torchrun) = the same 2 shards on 1 rank."""
    args = replace(TINY, task="wolves", shards=2)
    torchrun(replace(args, run_dir=str(tmp_path / "two")))
    one = train(replace(args, run_dir=str(tmp_path / "one")))
    assert one.dist.world == 1 and len(one.shards) == 2
    assert_same_run(checkpoint(tmp_path / "two"), checkpoint(tmp_path / "one"))


@pytest.fixture(scope="module")
def spsp_two_ranks(tmp_path_factory: pytest.TempPathFactory) -> tuple[Args, Path]:
    """SPSP on food, 2 of its 3 updates on 2 ranks: (its arguments, the run's checkpoint)."""
    root = tmp_path_factory.mktemp("spsp")
    args = replace(TINY, method="spsp", total_env_steps=3 * 4 * 8, run_dir=str(root / "two"))
    torchrun(replace(args, stop_after_updates=2))
    return args, root / "two"


@pytest.mark.slow  # two torchrun ranks: process start-up, gloo
def test_two_ranks_train_what_one_rank_does_spsp(spsp_two_ranks, tmp_path: Path) -> None:
    """With the semantic loss: its noise and its L1 and KL counts are global too. shards=0
    took one per rank, so the 1-rank run names the 2 shards."""
    args, two = spsp_two_ranks
    assert checkpoint(two)["args"]["shards"] == 2
    one = train(replace(args, shards=2, stop_after_updates=2, run_dir=str(tmp_path / "one")))
    assert_same_run(checkpoint(two), checkpoint(tmp_path / "one"))
    assert one.update == 2


# (b) ------------------------------------------------------------------------------------------
@pytest.mark.slow  # two torchrun ranks: process start-up, gloo
def test_a_two_rank_checkpoint_resumes_on_one_rank(spsp_two_ranks, tmp_path: Path) -> None:
    """Update 3 on 1 rank (--resume, in this process) = update 3 on 2 ranks (the launcher)."""
    _, two = spsp_two_ranks
    on_one, on_two = tmp_path / "on-one", tmp_path / "on-two"
    shutil.copytree(two, on_one)
    shutil.copytree(two, on_two)
    resumed = train(resume_args(on_one))
    assert resumed.dist.world == 1 and resumed.args.shards == 2 and resumed.update == 3
    run([sys.executable, "-m", "spsp_policy.ppo", "--resume", str(on_two), "--ranks", "2"])
    assert_same_run(checkpoint(on_one), checkpoint(on_two))
    assert untimed(checkpoint(on_one)["history"]) == untimed(checkpoint(on_two)["history"])


def untimed(history: str) -> list[dict]:
    """A run's history without its timings, to 4 significant digits (the losses, episodes)."""
    rows = json.loads(history)
    skip = {"env_steps_per_s", "wall_seconds"}
    return [
        {k: v if v is None else float(f"{v:.4g}") for k, v in row.items() if k not in skip}
        for row in rows
    ]


# (c) ------------------------------------------------------------------------------------------
# Fingerprints of TINY (bf16 off) after 2 updates of its one shard: |theta - theta_0| and the
# last update's value and semantic losses. The exact check is test_policy_training's bit-exact
# resume; these say the one-shard arithmetic did not change.
ONE_SHARD = {
    "transfer": (0.07031190057345196, 0.808669, 0.0),
    "spsp": (0.08080317673057454, 0.741369, 5.521454),
}


@pytest.mark.parametrize("method", ["transfer", "spsp"])
def test_one_shard_is_the_sharded_path(tmp_path: Path, method: str) -> None:
    args = replace(TINY, method=method, bf16=False, run_dir=str(tmp_path))
    trainer = train(args)
    (shard,) = trainer.shards  # its own streams, seeded from (seed, shard 0), as any shard's
    assert trainer.args.shards == 1 and shard.index == 0 and shard.sampler is not None
    fresh = torch.Generator().manual_seed(stream_seed(args.seed, 0, "actions"))
    assert not torch.equal(shard.sampler.get_state(), fresh.get_state())  # it drew the actions
    torch.manual_seed(args.seed)
    start = build_network(NetworkConfig(method=method, hidden=16))
    moved = sum(
        ((p.detach().double() - q.detach().double()) ** 2).sum()
        for p, q in zip(trainer.net.parameters(), start.parameters(), strict=True)
    )
    delta, loss_v, loss_ds = ONE_SHARD[method]
    last = trainer.history[-1]
    assert float(moved.sqrt()) == pytest.approx(delta, rel=1e-5)
    assert last["loss_v"] == pytest.approx(loss_v, rel=1e-5)
    assert last["loss_ds"] == pytest.approx(loss_ds, rel=1e-5)


@pytest.mark.parametrize("method", ["spsp", "spsp-skip", "spsp-rt"])
def test_every_spsp_network_trains_its_semantic_loss(tmp_path: Path, method: str) -> None:
    """L_ds, eq. (5)'s beta-VAE term, is in the update of every SPSP network, its variants too
    (the sharded path once added it for method "spsp" alone)."""
    trainer = train(replace(TINY, method=method, bf16=False, run_dir=str(tmp_path)))
    assert all(row["loss_ds"] > 0 for row in trainer.history), trainer.history


# the pieces -----------------------------------------------------------------------------------
def test_shard_counts_are_checked() -> None:
    with pytest.raises(ValueError, match="not divisible by shards"):
        replace(TINY, shards=3)
    with pytest.raises(ValueError, match="cannot be split over 2 ranks"):
        with_shards(replace(TINY, num_envs=6, shards=3), world=2, saved=None)
    assert with_shards(TINY, world=2, saved=None).shards == 2  # default: one per rank
    assert with_shards(TINY, world=1, saved=2).shards == 2  # a resumed run keeps its own
    assert with_shards(TINY, world=1, saved=None).shards == 1  # a plain process: as before


def test_the_launcher_uses_both_cores_unless_that_breaks_a_run() -> None:
    assert auto_ranks(TINY, saved=None, cores=2) == 2
    assert auto_ranks(TINY, saved=None, cores=16) == 2
    assert auto_ranks(TINY, saved=1, cores=2) == 1  # a run from before shards resumes alone
    assert auto_ranks(replace(TINY, threads=2), saved=None, cores=2) == 1
    assert auto_ranks(replace(TINY, num_envs=5), saved=None, cores=2) == 1
    assert auto_ranks(replace(TINY, ranks=3), saved=None, cores=2) == 3
    assert auto_ranks(replace(TINY, device="cuda"), saved=None, cores=2) == 1


def test_reward_scales_from_summed_moments_are_those_of_the_whole() -> None:
    """Several shards: each step's moments summed over the shards and merged at the end of the
    rollout give the scales that per-step updates with all the returns give."""
    cpu = torch.device("cpu")
    steps = [torch.randn(50, dtype=torch.float64) * 3 + t for t in range(4)]
    steps.insert(2, torch.zeros(0, dtype=torch.float64))  # a step without agents
    whole, parts = RunningMeanStd(cpu), RunningMeanStd(cpu)
    expected = []
    for x in steps:
        whole.update(x)
        expected.append(torch.sqrt(whole.var + 1e-8))
    got = parts.scales(torch.stack([moment_sums([x[:20], x[20:]]) for x in steps]))
    assert_close(torch.stack(got), torch.stack(expected))
    assert_close(parts.mean, whole.mean)
    assert_close(parts.count, whole.count)


def _loss_inputs(m: int, n: int = 3) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    logp, old_logp = -torch.rand(m, n, generator=g), -torch.rand(m, n, generator=g)
    entropy, advantages = torch.rand(m, n, generator=g), torch.randn(m, n, generator=g)
    values, old_values = torch.randn(m, n, generator=g), torch.randn(m, n, generator=g)
    returns = torch.randn(m, n, generator=g)
    mask = (torch.rand(m, n, generator=g) > 0.3).float()
    return [logp, entropy, old_logp, advantages, values, old_values, returns, mask]


def test_loss_of_parts_with_global_normalizers_sums_to_the_whole() -> None:
    inputs = _loss_inputs(10)
    coefs = dict(
        clip_coef=0.2, clip_value=True, vf_coef=0.5, pi_coef=1.0, ent_coef=0.01, ds_coef=0.0
    )
    whole = ppo_loss(*inputs, torch.zeros(()), **coefs)
    adv, mask = inputs[3], inputs[7]
    valid = adv[mask.bool()]
    moments, count = (valid.mean(), valid.std()), mask.sum()
    parts = [
        ppo_loss(
            *(x[rows] for x in inputs), torch.zeros(()), **coefs, adv_moments=moments, count=count
        )
        for rows in (slice(0, 4), slice(4, 10))
    ]
    for term in ("total", "policy", "value", "entropy", "approx_kl", "clipfrac"):
        assert_close(sum(getattr(p, term) for p in parts), getattr(whole, term), msg=term)


def test_semantic_part_matches_the_networks_vae_loss() -> None:
    """semantic_part copies networks.vae_loss with global counts: with one part and the same
    noise it must give the network's own L_ds (this breaks if networks.py changes it), and the
    parts of a split must add up to the whole."""
    torch.manual_seed(0)
    net = build_network(NetworkConfig(method="spsp", hidden=16))
    env = BatchedSwarmEnv(make_task("food", (1, 3)), 6, seed=3)
    obs = env.reset()
    encoded = net.encode(obs)
    torch.manual_seed(1)
    expected = net.semantic_loss(obs, encoded)
    torch.manual_seed(1)
    noise = torch.randn_like(encoded["z_disentangled"])
    agents = obs.agent_mask.float()
    sums = normalizer_terms(agents, torch.zeros_like(agents), obs).sum(0).float()
    norms = MinibatchNorms(sums[0], torch.zeros(()), torch.ones(()), sums[3])
    assert_close(semantic_part(net, obs, encoded, noise, norms), expected)
    halves = [slice(0, 2), slice(2, 6)]
    split = sum(
        semantic_part(
            net,
            obs.map(lambda x, h=h: x[h]),
            net.encode(obs.map(lambda x, h=h: x[h])),
            noise[h],
            norms,
        )
        for h in halves
    )
    assert_close(split, expected)
    out, _ = forward_encoded(net, obs)
    assert_close(out.logits, net(obs).logits)  # the same function as the network's forward


# --device cuda ---------------------------------------------------------------------------------
NO_GPU = "no CUDA device here: --device cuda (simulator, networks, PPO on the GPU) is untested"


@pytest.mark.skipif(not torch.cuda.is_available(), reason=NO_GPU)
@pytest.mark.parametrize(("method", "shards"), [("transfer", 1), ("spsp", 2)])
def test_cuda_end_to_end(tmp_path: Path, method: str, shards: int) -> None:
    args = replace(TINY, method=method, shards=shards, device="cuda", total_env_steps=3 * 4 * 8)
    first = train(replace(args, run_dir=str(tmp_path), stop_after_updates=2))
    assert all(p.device.type == "cuda" for p in first.net.parameters())
    for shard in first.shards:
        assert all(t.device.type == "cuda" for t in shard.env.state.tensors().values())
        assert shard.next_obs.self_state.device.type == "cuda"
    resumed = train(replace(args, run_dir=str(tmp_path)))
    assert resumed.update == 3
    assert all(torch.isfinite(p).all() for p in resumed.net.parameters())


@pytest.mark.skipif(torch.cuda.device_count() < 2, reason="needs 2 CUDA devices for 2 NCCL ranks")
def test_two_gpus_train_what_one_gpu_does(tmp_path: Path) -> None:
    args = replace(TINY, method="spsp", shards=2, device="cuda")
    torchrun(replace(args, run_dir=str(tmp_path / "two")))
    train(replace(args, run_dir=str(tmp_path / "one")))
    got, expected = checkpoint(tmp_path / "two"), checkpoint(tmp_path / "one")
    for name, value in expected["net"].items():  # CUDA kernels need not be bit-reproducible
        assert_close(got["net"][name], value, rtol=1e-3, atol=1e-4, msg=name)
