"""Command memory (NetworkConfig.command_memory = c): the env's last c commands per robot, reset
with each episode, with and without latency; an exact resume with them; a policy grown from one
without memory gives its logits; the policy file, training and deployment carry c."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import pytest
import torch
from training_runs import TINY as TINY_RUN
from training_runs import straight_and_resumed

from spsp_policy.deployment import BatchedBrains, RobotBrain, swarm_rollout_actions
from spsp_policy.evaluate import EvalSpec, run_episodes
from spsp_policy.exchange import Command, Exchange
from spsp_policy.networks import NetworkConfig, build_network
from spsp_policy.policy_io import config_path, load_policy, save_policy
from spsp_policy.ppo import Args, Trainer, parse_args
from spsp_policy.ppo.train import load_weights_into
from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.latency import LatencyConfig
from spsp_sim.observations import Observation, build_observations
from spsp_sim.pymunk_world import PymunkSwarmWorld
from spsp_sim.tasks import FoodCollection, WolvesPredation, make_task

# the feature of each action, written out: the unit force direction, zero for the no-op
FEATURE = {0: (1.0, 0.0), 1: (-1.0, 0.0), 2: (0.0, 1.0), 3: (0.0, -1.0), 4: (0.0, 0.0)}
LATENCIES = {
    "none": None,
    "delay 0-2": LatencyConfig(delay_ticks=(0.0, 2.0)),
    "delay 1, deeper memory": LatencyConfig(delay_ticks=(1.0, 1.0)),
    "dropped links": LatencyConfig(drop_vectors=0.3),
}


def expected_row(history: list[list[int]], robot: int, c: int) -> torch.Tensor:
    """[2c] a robot's features from its env's actions since its episode began (newest first),
    by hand: each one's direction, then zeros for the commands not sent yet."""
    own = [actions[robot] for actions in history][:c]
    values = [x for a in own for x in FEATURE[a]] + [0.0] * (2 * (c - len(own)))
    return torch.tensor(values)


@pytest.mark.parametrize("latency", list(LATENCIES.values()), ids=list(LATENCIES))
@pytest.mark.parametrize("c", [1, 2, 5])
def test_the_env_remembers_each_robots_last_commands_until_its_episode_ends(
    latency: LatencyConfig | None, c: int
) -> None:
    """Newest first, none before the first; an env that resets (alone: the others keep theirs)
    starts with none again."""
    task = FoodCollection(3, noop_action=True, max_steps=30)
    env = BatchedSwarmEnv(task, num_envs=4, seed=2, latency=latency, command_memory=c)
    obs = env.reset()
    assert obs.commands.shape == (4, 3, 2 * c) and not obs.commands.any()
    gen = torch.Generator().manual_seed(5)
    history: list[list[list[int]]] = [[] for _ in range(4)]
    resets = 0
    for step in range(12):
        if step in (4, 9):  # env 1, then envs 0 and 3, end their episodes at this step
            ending = [1] if step == 4 else [0, 3]
            env.state.step[ending] = task.max_steps - 1
        actions = torch.randint(0, task.num_actions, (4, 3), generator=gen)
        result = env.step(actions)
        for e in range(4):
            history[e] = [actions[e].tolist(), *history[e]]
            if result.done[e]:
                history[e], resets = [], resets + 1
        for e in range(4):
            for i in range(3):
                want = expected_row(history[e], i, c)
                assert torch.equal(result.observation.commands[e, i], want), (step, e, i)
    assert resets == 3


@pytest.mark.parametrize("latency", list(LATENCIES.values()), ids=list(LATENCIES))
def test_memory_changes_nothing_but_the_commands(latency: LatencyConfig | None) -> None:
    """With c = 2 the episodes, the delays and every other observation field are those of c = 0
    bit for bit; c = 0 observes no commands."""
    task = WolvesPredation(3, 1, 2)
    plain = BatchedSwarmEnv(task, num_envs=6, seed=4, latency=latency)
    remembering = BatchedSwarmEnv(task, num_envs=6, seed=4, latency=latency, command_memory=2)
    gen = torch.Generator().manual_seed(1)
    for _ in range(6):
        actions = torch.randint(0, task.num_actions, (6, 3), generator=gen)
        a, b = plain.step(actions).observation, remembering.step(actions).observation
        assert a.commands.shape == (6, 3, 0)
        for f in fields(Observation):
            if f.name != "commands":
                assert torch.equal(getattr(a, f.name), getattr(b, f.name)), f.name
        assert torch.equal(plain.state.pos, remembering.state.pos)
    if latency is not None and latency.active:
        assert torch.equal(plain.latency.queue, remembering.latency.queue)  # deep enough


def test_the_pymunk_world_remembers_as_the_batched_env() -> None:
    """The same start and actions: the same command features; a continuous command (-1) is
    none of the discrete actions, so it is remembered as no command."""
    task = FoodCollection(4, noop_action=True)
    env = BatchedSwarmEnv(task, num_envs=1, seed=3, command_memory=3)
    world = PymunkSwarmWorld(task, command_memory=3)
    world.reset(env.state)
    gen = torch.Generator().manual_seed(2)
    for _ in range(4):
        actions = torch.randint(0, task.num_actions, (1, 4), generator=gen)
        env.step(actions)
        world.step(actions[0])
        assert torch.equal(world.observe().commands, env.observe().commands)
    world.step(torch.tensor([-1, 0, 0, 0]), torch.ones(4, 2))
    assert world.observe().commands[0, 0].tolist()[:2] == [0.0, 0.0]
    assert world.reset().commands.abs().sum() == 0


TINY = replace(TINY_RUN, command_memory=2)


@pytest.mark.parametrize("shards", [1, 2])
@pytest.mark.parametrize("delay", [(0.0, 0.0), (0.0, 2.0)], ids=["no delay", "delay 0-2"])
def test_training_with_command_memory_resumes_exactly(
    tmp_path: Path, shards: int, delay: tuple[float, float]
) -> None:
    """The env's last commands are in the checkpoint (the latency's queue, or the env's own):
    stopped after an update mid-episode and resumed, the run is the uninterrupted one."""
    args = replace(TINY, shards=shards, delay_ticks=delay)
    straight, resumed = straight_and_resumed(args, tmp_path)
    assert all(s.env.command_memory == 2 for s in straight.shards)
    assert any(s.next_obs.commands.any() for s in straight.shards)
    for a, b in zip(straight.shards, resumed.shards, strict=True):
        assert torch.equal(a.env.commands.queue, b.env.commands.queue)
        assert torch.equal(a.next_obs.commands, b.next_obs.commands)


def random_commands(state, c: int, seed: int) -> torch.Tensor:
    """Any commands [B, n, c], none sent included."""
    gen = torch.Generator().manual_seed(seed)
    shape = (state.num_envs, state.num_learners, c)
    return torch.randint(C.NO_COMMAND, C.NUM_ACTIONS_WITH_NOOP, shape, generator=gen)


@pytest.mark.parametrize("method", ["spsp", "transfer", "spsp-nomix"])
def test_init_from_a_policy_without_memory_gives_its_logits(method: str) -> None:
    """--init-from a policy with a shorter memory (none, or 1 of 3): every weight copied, the
    new commands' columns at zero, so the logits and values are the source's to the last bit,
    whatever the commands; a longer memory cannot go into a shorter one."""
    torch.manual_seed(0)
    state = make_task("food", 5, noop_action=True).sample(3, torch.Generator().manual_seed(1))
    commands = random_commands(state, 3, seed=2)
    for before, after in ((0, 2), (1, 3)):
        config = NetworkConfig.for_method(method, hidden=32, num_actions=5)
        source = build_network(replace(config, command_memory=before)).eval()
        grown = build_network(replace(config, command_memory=after)).eval()
        load_weights_into(grown, source, "source.safetensors")
        for name, value in source.state_dict().items():
            if name not in grown.command_weights():
                assert torch.equal(grown.state_dict()[name], value), name
        for name in grown.command_weights():
            assert not grown.state_dict()[name][:, 2 * before :].any(), name
        with torch.no_grad():
            want = source(
                build_observations(state, commands=commands[..., :before] if before else None)
            )
            got = grown(build_observations(state, commands=commands[..., :after]))
        assert torch.equal(want.logits, got.logits) and torch.equal(want.value, got.value)
        with pytest.raises(ValueError, match="differs from this run's"):
            load_weights_into(source, grown, "longer.safetensors")
    # every layer that reads the commands is used: each one's weights alone move the logits
    obs = build_observations(state, commands=commands[..., :3])
    with torch.no_grad():
        for name in grown.command_weights():
            grown.get_parameter(name).zero_()
        blind = grown(obs).logits
        for name in grown.command_weights():
            grown.get_parameter(name).normal_()
            assert not torch.equal(grown(obs).logits, blind), name
            grown.get_parameter(name).zero_()


def test_networks_refuse_observations_of_another_memory_and_configs_without_a_self_encoder() -> (
    None
):
    net = build_network(NetworkConfig.for_method("spsp-rt", hidden=16))
    state = make_task("food", 3).sample(2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="command_memory=2"):
        net(build_observations(state))  # no commands
    with pytest.raises(ValueError, match="command_memory=2"):
        net.encode(build_observations(state, commands=random_commands(state, 1, 0)))
    with pytest.raises(ValueError, match=">= 0"):
        NetworkConfig(method="spsp", command_memory=-1)
    with pytest.raises(ValueError, match="entity_embedding"):
        NetworkConfig(method="spsp", entity_embedding=False, command_memory=1)


def test_the_policy_file_and_training_carry_c(tmp_path: Path) -> None:
    """c is saved in the network config (a file without it: none); --command-memory sets the
    trainer's network and envs; spsp-rt's 2 is the method's; evaluation reads it from the file."""
    net = build_network(NetworkConfig.for_method("transfer", hidden=16, command_memory=3))
    path = save_policy(tmp_path / "c.safetensors", net, {"task": {"name": "food", "n_agents": 3}})
    assert json.loads(config_path(path).read_text())["network"]["command_memory"] == 3
    assert load_policy(path)[0].config == net.config
    plain = save_policy(tmp_path / "p.safetensors", build_network(NetworkConfig("spsp", 16)), {})
    record = json.loads(config_path(plain).read_text())
    del record["network"]["command_memory"]  # as every file written before command memory
    config_path(plain).write_text(json.dumps(record))
    assert load_policy(plain)[0].config.command_memory == 0
    args = parse_args(["--command-memory", "3", "--method", "transfer", "--hidden", "16"])
    assert args.command_memory == 3 and Args().command_memory == 0
    trainer = Trainer(replace(args, num_envs=4, progress=False, tensorboard=False))
    assert trainer.net.config.command_memory == 3
    assert trainer.shards[0].next_obs.commands.shape[-1] == 6
    rt = Trainer(replace(TINY, method="spsp-rt", command_memory=0, num_envs=4))
    assert rt.net.config.command_memory == 2 and rt.shards[0].env.command_memory == 2
    for backend in ("mpe", "pymunk"):  # the network refuses observations without its memory
        spec = EvalSpec(task="food", n_agents=3, episodes=2, num_envs=2, backend=backend)
        assert len(run_episodes(net.eval(), spec)) == 2


@pytest.mark.parametrize("method", ["spsp-rt", "transfer"])
def test_robots_remember_what_they_published_as_the_env_does(method: str) -> None:
    """In lockstep without delay a robot's remembered commands are the env's last actions: the
    brains' observations (alone and batched) are the env's, and so are their actions; a new
    episode forgets them, and a new policy's brain goes on with them."""
    torch.manual_seed(4)
    n, c = 4, 2
    config = NetworkConfig.for_method(method, hidden=32, num_actions=5, command_memory=c)
    net = build_network(config).eval()
    task = FoodCollection(n, noop_action=True)
    env = BatchedSwarmEnv(task, num_envs=1, seed=6, command_memory=c, neighbours_k=8)
    slot_ids = list(range(10, 10 + n))
    brains = {rid: RobotBrain(net, rid, C.ROLE_SHEEP) for rid in slot_ids}
    batch = BatchedBrains(net, slot_ids, C.ROLE_SHEEP)
    for _ in range(4):
        obs = env.observe()
        for rid, slot in zip(slot_ids, range(n), strict=True):
            mine = brains[rid].perceive(env.state, slot_ids).observation.commands[0, slot]
            assert torch.equal(mine, obs.commands[0, slot])
        for rid in slot_ids:  # the container's brains remember what the robots published
            batch.brains[rid].memory.commands = list(brains[rid].memory.commands)
        together = batch.perceive(env.state, slot_ids)
        assert torch.equal(together[slot_ids[0]].observation.commands, obs.commands)
        actions = swarm_rollout_actions(brains, env.state, slot_ids, episode=1)
        with torch.no_grad():
            assert [actions[rid] for rid in slot_ids] == net(obs).logits[0].argmax(-1).tolist()
        env.step(torch.tensor([[actions[rid] for rid in slot_ids]]))
    assert env.observe().commands.any()
    swarm_rollout_actions(brains, env.state, slot_ids, episode=2)  # a new episode's first tick
    assert all(len(b.memory.commands) == 1 for b in brains.values())
    fresh = RobotBrain(net, slot_ids[0], C.ROLE_SHEEP)
    fresh.memory.take_over(brains[slot_ids[0]].memory)
    assert fresh.memory.row() == brains[slot_ids[0]].memory.row()


@pytest.mark.parametrize("deferred", [False, True])
def test_the_exchange_remembers_each_command_and_forgets_an_old_episode(deferred: bool) -> None:
    """A robot alone (no neighbours): each tick's command is remembered as it is made, newest
    first; a tick of a new episode starts with none; a new brain (a new policy) keeps them."""
    torch.manual_seed(1)
    net = build_network(NetworkConfig.for_method("spsp-rt", hidden=16)).eval()
    state = make_task("food", 1).sample(1, torch.Generator().manual_seed(0))
    brain = RobotBrain(net, 7, C.ROLE_SHEEP)
    ex = Exchange(brain, timeout_s=1.0, clock=lambda: 0.0, deferred=deferred)
    batch = BatchedBrains(net, [7], C.ROLE_SHEEP)
    sent = []
    for tick, episode in ((1, 1), (2, 1), (3, 1), (4, 2)):
        if episode == 2:
            assert brain.memory.row() == [sent[-1], sent[-2]]
        events = ex.start(tick, state, [7], episode)
        if deferred:  # as a container computes the round, with the action
            request = ex.request
            assert request is not None and request.last
            ((h, action),) = batch.interact(0, [(request.own, request.neighbours)], [True])
            events += ex.resolve(h, action)
        (command,) = [e for e in events if isinstance(e, Command)]
        sent.append(command.action)
    assert brain.memory.row() == [sent[-1], C.NO_COMMAND]  # episode 2: one command so far
    other = RobotBrain(net, 7, C.ROLE_SHEEP)
    ex.use(other)
    assert other.memory.row() == [sent[-1], C.NO_COMMAND] and other.memory.episode == 2
