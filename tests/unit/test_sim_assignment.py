"""The batched C assignment solver against scipy, with masks and warm starts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import linear_sum_assignment

from spsp_sim.assignment import batched_assignment
from spsp_sim.tasks import FoodCollection, matched_food_distances


def scipy_reference(cost, rows, cols):
    mean, worst = np.zeros(len(cost)), np.zeros(len(cost))
    for b in range(len(cost)):
        c = cost[b][np.ix_(rows[b], cols[b])]
        if c.size:
            r, k = linear_sum_assignment(c)
            mean[b], worst[b] = c[r, k].mean(), c[r, k].max()
    return mean, worst


@pytest.mark.parametrize(("rows", "cols"), [(1, 1), (3, 3), (24, 24), (3, 5), (6, 4)])
@pytest.mark.parametrize("masked", [False, True])
def test_matches_scipy(rows: int, cols: int, masked: bool) -> None:
    rng = np.random.default_rng(rows * 100 + cols)
    cost = rng.random((200, rows, cols))
    row_ok = rng.random((200, rows)) > (0.3 if masked else -1)
    col_ok = rng.random((200, cols)) > (0.3 if masked else -1)
    got = batched_assignment(cost, row_ok, col_ok)
    want = scipy_reference(cost, row_ok, col_ok)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_any_warm_start_gives_the_exact_answer() -> None:
    rng = np.random.default_rng(7)
    cost = rng.random((100, 8, 8))
    ok = np.ones((100, 8), dtype=bool)
    want = scipy_reference(cost, ok, ok)
    for potential in (np.zeros((100, 8)), rng.normal(size=(100, 8)) * 5):
        for _ in range(3):  # duals carried over between calls, costs drifting
            cost = cost + rng.normal(size=cost.shape) * 0.05
            want = scipy_reference(cost, ok, ok)
            np.testing.assert_allclose(
                batched_assignment(cost, ok, ok, potential), want, atol=1e-12
            )


def test_bad_potential_buffer_is_refused() -> None:
    ok = np.ones((2, 3), dtype=bool)
    with pytest.raises(ValueError, match="float64 of shape"):
        batched_assignment(np.zeros((2, 3, 3)), ok, ok, np.zeros((2, 4)))


def test_scipy_fallback_agrees() -> None:
    rng = np.random.default_rng(1)
    cost, ok = rng.random((20, 5, 5)), np.ones((20, 5), dtype=bool)
    np.testing.assert_allclose(
        batched_assignment(cost, ok, ok, use_c=False), batched_assignment(cost, ok, ok)
    )


def test_task_matching_survives_dropouts_and_reuses_its_duals() -> None:
    state = FoodCollection(6).sample(32, torch.Generator().manual_seed(0))
    state.exists[:5, 2] = False  # robots dropped out
    mean, _ = matched_food_distances(state)
    cost = torch.cdist(state.pos, state.landmark_pos).double().numpy()
    want, _ = scipy_reference(cost, state.exists.numpy(), state.landmark_exists.numpy())
    np.testing.assert_allclose(mean.numpy(), want, atol=1e-6)
    assert state.assignment_duals[5:].abs().sum() > 0  # square problems kept their duals


def test_distance_cache_follows_position_writes() -> None:
    state = FoodCollection(3).sample(1, torch.Generator().manual_seed(0))
    first = state.distances().agent_agent.clone()
    state.pos[0, 0] += 0.1  # in place
    assert not torch.equal(state.distances().agent_agent, first)
    state.pos = state.pos.clone()  # replaced: same values, recomputed equal
    assert torch.allclose(state.distances().agent_agent, torch.cdist(state.pos, state.pos))


@pytest.mark.parametrize(("rows", "cols"), [(3, 3), (24, 24), (3, 5), (6, 4)])
@pytest.mark.parametrize("use_c", [True, False])
def test_each_rows_own_matched_cost(rows: int, cols: int, use_c: bool) -> None:
    """`rows_out`: a matched row's cost is its own, as scipy matches it; a present row left
    unmatched (more rows than columns) gets the mean; an absent row 0."""
    rng = np.random.default_rng(rows * 7 + cols)
    cost = rng.random((100, rows, cols))
    row_ok, col_ok = rng.random((100, rows)) > 0.3, rng.random((100, cols)) > 0.3
    own = np.full((100, rows), -1.0)
    mean, _ = batched_assignment(cost, row_ok, col_ok, use_c=use_c, rows_out=own)
    for b in range(100):
        present, cols_b = np.flatnonzero(row_ok[b]), np.flatnonzero(col_ok[b])
        want = np.where(row_ok[b], mean[b], 0.0)
        if present.size and cols_b.size:
            r, k = linear_sum_assignment(cost[b][np.ix_(present, cols_b)])
            want[present[r]] = cost[b][present[r], cols_b[k]]
        else:
            want[:] = 0.0
        np.testing.assert_allclose(own[b], want, atol=1e-12)
    with pytest.raises(ValueError, match="rows_out must be"):
        batched_assignment(cost, row_ok, col_ok, rows_out=np.zeros((100, rows + 1)))


def test_the_own_food_reward_tells_each_sheep_its_own_distance() -> None:
    """Sheep 0 on its food, sheep 1 half a metre from its own: the team reward gives both
    -0.25, the own reward 0 and -0.5 (the same mean); success needs both within 0.1 m."""
    gen = torch.Generator().manual_seed(0)
    team, own = FoodCollection(2), FoodCollection(2, reward="own")
    state = team.sample(1, gen)
    state.landmark_pos[0] = torch.tensor([[-0.5, -0.5], [0.5, 0.5]])
    state.pos[0] = torch.tensor([[-0.5, -0.5], [0.5, 0.0]])
    state.vel.zero_()
    assert team.outcome(state).reward[0].tolist() == pytest.approx([-0.25, -0.25])
    assert own.outcome(state).reward[0].tolist() == pytest.approx([0.0, -0.5])
    with pytest.raises(ValueError, match="food reward must be one of"):
        FoodCollection(2, reward="mean")


@pytest.mark.parametrize("reward", ["team", "own"])
def test_the_success_bonus_comes_at_the_step_the_episode_succeeds(reward: str) -> None:
    """Both sheep within 0.1 m: each gets the bonus on top of its distance reward; one sheep
    0.15 m away: no success and no bonus for either; without a bonus, the paper's reward."""
    gen = torch.Generator().manual_seed(0)
    plain, bonus = (
        FoodCollection(2, reward=reward),
        FoodCollection(2, reward=reward, success_bonus=2.0),
    )
    state = plain.sample(1, gen)
    state.landmark_pos[0] = torch.tensor([[-0.5, -0.5], [0.5, 0.5]])
    state.vel.zero_()
    for sheep_1, solved in (([0.5, 0.45], True), ([0.5, 0.35], False)):
        state.pos[0] = torch.tensor([[-0.5, -0.5], sheep_1])
        base, with_bonus = plain.outcome(state), bonus.outcome(state)
        assert bool(with_bonus.success[0]) == bool(base.success[0]) == solved
        gained = (with_bonus.reward - base.reward)[0].tolist()
        assert gained == pytest.approx([2.0, 2.0] if solved else [0.0, 0.0])
    with pytest.raises(ValueError, match="success bonus must be finite and >= 0"):
        FoodCollection(2, success_bonus=-1.0)
