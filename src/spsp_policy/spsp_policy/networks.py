"""The two policy networks: SPSP (the paper's section 3) and the TRANSFER baseline.

Both read the same `Observation` and split the same way, so that a robot can run its part alone:

    message = net.encode(obs)                     # per agent, from its own observation only
    h = net.interact(message, adjacency, round)   # `net.interaction_rounds` times, each needing
                                                  # the neighbours' output of the previous round
    logits, value = net.heads(h)

With topological neighbourhoods (`NetworkConfig.neighbours_k` = K) the observations hold K slots
per group and K interaction slots (`spsp_sim.observations`), and the batched interaction gathers
the K neighbours' vectors instead of attending over all n: O(n K) per sample, not O(n^2).

With command memory (`NetworkConfig.command_memory` = c) the robot's own last c commands
(`Observation.commands`, 2c numbers) enter beside its own state, in the layers that read it
(`own_embedding`): SPSP's HGAT embedding and output layer, TRANSFER's agent encoder.

SPSP exchanges its semantic vector h_o once (one GAT step); TRANSFER runs three rounds of
inter-agent attention with shared weights. One set of weights serves every agent and every
swarm size: nothing depends on the number of entities.

The entity attention of both networks and SPSP's decoder loss are the ops of `spsp_policy.fused`:
on CPU fused C kernels, without the [B, n, M, H] per-entity tensors; elsewhere, without a
compiler or with SPSP_FUSED=0, the ops' own plain PyTorch references, the same functions of the
same parameters. The networks call them alike either way.

Both networks are in this one file, over 400 lines: they share the config, the interface and the
attention layers, and each reads best beside the other.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from spsp_policy import fused
from spsp_policy.attention import gather_rows, masked_softmax
from spsp_sim import constants as C
from spsp_sim.observations import Observation, slot_limit

# the layers that read the commands: SPSP's HGATs' two (embedding, output), TRANSFER's one
COMMAND_LAYERS = ("embed_commands", "out_commands", "command_encoder")


def check_commands(obs: Observation, command_memory: int) -> None:
    """Refuse observations whose command memory is not this network's: built with another c,
    they would give another policy than the one trained (or none at all)."""
    width = obs.commands.shape[-1]
    if width != 2 * command_memory:
        raise ValueError(
            f"observations with {width // 2} remembered commands for a network with "
            f"command_memory = {command_memory}: build them with the env's or brain's "
            f"command_memory={command_memory}"
        )


def own_embedding(embed: nn.Sequential, commands: nn.Linear | None, obs: Observation) -> Tensor:
    """ReLU(FC(own state)) of `embed` (Linear, ReLU); with command memory, the commands enter
    the same first layer: ReLU(W_s s + b + W_c c), W_c the layer's columns for them. They are a
    Linear of their own so that W_c = 0 adds exact zeros: a policy grown from one without
    memory (`--init-from`) gives its logits to the last bit, whatever order a matmul sums in."""
    if commands is None:
        return embed(obs.self_state)
    return F.relu(embed[0](obs.self_state) + commands(obs.commands))


class GraphAttention(nn.Module):
    """One GAT layer in the form of the paper's eq. (1), with the sum over W h_j:

    h_i' = ReLU( sum_j alpha_ij W h_j [+ W_self h_i] ),
    alpha_ij = softmax_j LeakyReLU(a^T [W h_i || W h_j]).

    `skip` adds the node's own term W_self h_i. The interaction GAT needs it: a^T [W h_i || W h_j]
    splits into a query part, the same for every j, and a key part, so every agent ranks its
    neighbours alike ("static attention", Brody et al. 2022). Agents that all see each other
    then get the same h_c and act identically; without the skip, SPSP trained to exactly equal
    action distributions for all three sheep and never covered three foods.
    """

    def __init__(self, in_dim: int, out_dim: int, skip: bool = False) -> None:
        super().__init__()
        self.W = nn.Linear(in_dim, out_dim, bias=False)
        self.a_query = nn.Linear(out_dim, 1, bias=False)  # a = [a_query; a_key]
        self.a_key = nn.Linear(out_dim, 1, bias=False)
        self.W_self = nn.Linear(in_dim, out_dim, bias=False) if skip else None

    def _own_term(self, h: Tensor) -> Tensor | float:
        return self.W_self(h) if self.W_self is not None else 0.0

    def forward(self, query: Tensor, keys: Tensor, mask: Tensor) -> Tensor:
        """query [*, D], keys [*, M, D], mask [*, M] -> [*, out].

        W is linear, so a_key^T W h_j = (W^T a_key)^T h_j and sum_j alpha_ij W h_j =
        W sum_j alpha_ij h_j: the keys are never projected, which makes attention over many
        entities nearly free. The result is the same function.
        """
        key_vector = self.a_key.weight @ self.W.weight  # [1, D]
        key_scores = (keys @ key_vector.T).squeeze(-1)  # [*, M]
        scores = F.leaky_relu(self.a_query(self.W(query)) + key_scores, 0.2)
        alpha = masked_softmax(scores, mask)
        return F.relu(self.W((alpha.unsqueeze(-2) @ keys).squeeze(-2)) + self._own_term(query))

    def forward_embedded(
        self, query: Tensor, features: Tensor, mask: Tensor, embed: nn.Linear
    ) -> Tensor:
        """`forward(query, ReLU(embed(features)), mask)` by the fused op (`spsp_policy.fused`),
        which never stores the embedded keys [*, M, D]."""
        key_vector = (self.a_key.weight @ self.W.weight).squeeze(0)  # [D]
        offset = self.a_query(self.W(query)).squeeze(-1)  # the query's part of every score
        pooled = fused.embed_attend(
            features, mask, embed.weight, embed.bias, key_vector, offset, slope=0.2
        )
        return F.relu(self.W(pooled) + self._own_term(query))

    def forward_dense(self, h: Tensor, mask: Tensor) -> Tensor:
        """Every node attends over the others: h [B, n, D], mask [B, n, n] -> [B, n, out].

        Same result as `forward` with keys = all nodes, projecting each node once, not n times.
        """
        wh = self.W(h)
        scores = F.leaky_relu(self.a_query(wh) + self.a_key(wh).transpose(-1, -2), 0.2)
        return F.relu(masked_softmax(scores, mask) @ wh + self._own_term(h))

    def forward_gathered(self, h: Tensor, neighbours: Tensor, mask: Tensor) -> Tensor:
        """Every node attends over its S neighbour slots: h [B, n, D], neighbours [B, n, S]
        (node indices), mask [B, n, S] -> [B, n, out]. `forward_dense` on a sparse adjacency,
        at O(n S) instead of O(n^2): each node is projected once, then gathered."""
        wh = self.W(h)
        key_scores = gather_rows(self.a_key(wh), neighbours).squeeze(-1)  # [B, n, S]
        scores = F.leaky_relu(self.a_query(wh) + key_scores, 0.2)
        alpha = masked_softmax(scores, mask)
        pooled = (alpha.unsqueeze(-2) @ gather_rows(wh, neighbours)).squeeze(-2)
        return F.relu(pooled + self._own_term(h))


class HeterogeneousGAT(nn.Module):
    """HGAT: an individual-level GAT per entity group, then group-level attention.

    h_m = GAT_m(self, group m); beta = softmax_m f(h_m) over the non-empty groups;
    h_e = sum_m beta_m h_m; output ReLU(FC([h_e, own state])).

    With `embed`, the GAT nodes are ReLU(FC(features)) of the agent and of each entity (one FC
    per group), not the raw 5 numbers. On raw features a GAT pools linearly: W sum_j alpha_j e_j
    holds at most 5 numbers per group, the attention-weighted mean of the entities, so the
    positions of three foods reach the policy as one average. SPSP's first run, on raw
    features, stayed at 0% success for 3.2M steps while TRANSFER (which embeds entities first)
    solved the task.

    `command_memory` c: the agent's last c commands (2c numbers) go wherever its own state goes:
    into its embedding, the GATs' query (`own_embedding`; it needs `embed`, as the raw query
    shares W with the entities), and into the output FC([h_e, own state, commands]), the layer
    through which the own state reaches h_o (the query's share of a score is the same for every
    entity, so it moves the attention little).
    """

    def __init__(self, hidden: int, embed: bool = True, command_memory: int = 0) -> None:
        super().__init__()
        if command_memory and not embed:
            raise ValueError(
                "command_memory needs entity_embedding: the commands enter the own "
                "state's embedding, which the raw HGAT has not"
            )
        node = hidden if embed else C.ENTITY_FEATURES
        self.embed_self = (
            nn.Sequential(nn.Linear(C.SELF_FEATURES, hidden), nn.ReLU()) if embed else None
        )
        self.embed_commands = (
            nn.Linear(2 * command_memory, hidden, bias=False) if command_memory else None
        )
        self.embed = nn.ModuleList(
            nn.Sequential(nn.Linear(C.ENTITY_FEATURES, hidden), nn.ReLU())
            if embed
            else nn.Identity()
            for _ in C.GROUPS
        )
        self.individual = nn.ModuleList(GraphAttention(node, hidden) for _ in C.GROUPS)
        self.group_score = nn.Linear(hidden, 1)
        self.out = nn.Linear(hidden + C.SELF_FEATURES, hidden)
        # the output layer's columns for the commands, beside the own state's (own_embedding)
        self.out_commands = (
            nn.Linear(2 * command_memory, hidden, bias=False) if command_memory else None
        )

    def forward(self, obs: Observation) -> Tensor:
        """-> [B, n, hidden]. The embedded entities are pooled by the fused op
        (`GraphAttention.forward_embedded`). The group-level attention is a sum of beta_m h_m
        over the groups with slots: a group without slots has h_m = 0 and beta_m = 0, so leaving
        it out is the same function, and the per-row [1, 3] x [3, H] products (tiny batched
        matmuls, slow forward and backward) become multiply-adds."""
        # without the embedding the query shares W with the entities: both have 5 features
        if self.embed_self is not None:
            query = own_embedding(self.embed_self, self.embed_commands, obs)
        else:
            query = obs.self_state
        h_m, scores, nonempty = [], [], []
        groups = zip(self.embed, self.individual, obs.groups(), strict=True)
        for embed, gat, (entities, mask) in groups:
            if entities.shape[-2] == 0:  # a group with no slots in this task
                continue
            if self.embed_self is not None:
                h_m.append(gat.forward_embedded(query, entities, mask, embed[0]))
            else:  # raw features: the GAT pools them as they are
                h_m.append(gat(query, entities, mask))
            scores.append(self.group_score(h_m[-1]).squeeze(-1))
            nonempty.append(mask.any(-1))
        h_e = query.new_zeros(*query.shape[:-1], self.group_score.in_features)
        if h_m:
            beta = masked_softmax(torch.stack(scores, dim=-1), torch.stack(nonempty, dim=-1))
            h_e = beta[..., 0, None] * h_m[0]
            for m in range(1, len(h_m)):
                h_e = h_e + beta[..., m, None] * h_m[m]
        pre = self.out(torch.cat([h_e, obs.self_state], dim=-1))
        if self.out_commands is not None:  # the commands beside the own state (own_embedding)
            pre = pre + self.out_commands(obs.commands)
        return F.relu(pre)


def entity_sequence(obs: Observation) -> tuple[Tensor, Tensor]:
    """The observation as one masked entity sequence [B, n, M, 5], [B, n, M] (phi1, phi2, phi3)."""
    entities = torch.cat([e for e, _ in obs.groups()], dim=-2)
    mask = torch.cat([m for _, m in obs.groups()], dim=-1)
    return entities, mask


@dataclass(frozen=True)
class NetworkConfig:
    """Everything that fixes a network's shapes; saved beside the weights and checked on load."""

    method: str  # a name of METHODS: "spsp", "transfer" or an SPSP variant
    hidden: int = 128
    num_actions: int = C.NUM_ACTIONS
    factors: int = 8  # K, semantic factors of Z_d and Z_m (SPSP)
    beta: float = 4.0  # beta of the beta-VAE loss (SPSP)
    decoder_hidden: int = 32  # BiLSTM width of the VAE decoder (SPSP)
    entity_embedding: bool = True  # HGAT nodes embedded by an FC layer (SPSP; see HGAT)
    mixture_module: bool = True  # Z_m from HGAT_m and the mixture module (SPSP)
    semantic_skip: bool = False  # h_o also reads HGAT_m's output past the 2K factors (SPSP)
    rounds: int = 3  # inter-agent attention rounds (TRANSFER)
    # K of the topological neighbourhoods the observations are built with (both methods; the
    # parameters do not depend on it); 0: every entity in range, as files without it
    neighbours_k: int = C.NEIGHBOURS_ALL
    self_features: int = C.SELF_FEATURES
    entity_features: int = C.ENTITY_FEATURES
    # c: the robot's own last c commands beside its own state (Observation.commands); 0: none,
    # as files without it
    command_memory: int = 0

    def __post_init__(self) -> None:
        slot_limit(self.neighbours_k)  # refuses a negative K
        if self.command_memory < 0:
            raise ValueError(f"command_memory must be >= 0 (0: none), got {self.command_memory}")
        if self.command_memory and not self.entity_embedding:
            raise ValueError(
                "command_memory needs entity_embedding (the commands enter the own "
                "state's embedding)"
            )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def for_method(cls, method: str, **fields: Any) -> NetworkConfig:
        """The config of a method by name: its variant's settings over the given fields, and
        its defaults (`METHOD_DEFAULTS`) for the fields given as None or not at all."""
        if method not in METHODS:
            raise ValueError(f"unknown method {method!r}; choose one of {sorted(METHODS)}")
        given = {k: v for k, v in fields.items() if v is not None}
        defaults, fixed = METHOD_DEFAULTS.get(method, {}), METHODS[method][1]
        return cls(method=method, **{**defaults, **given, **fixed})


@dataclass
class PolicyOutput:
    logits: Tensor  # [B, n, A]
    value: Tensor  # [B, n]
    semantic_loss: Tensor  # scalar L_ds (0 for TRANSFER)
    message: Tensor  # [B, n, H] what the agent sends its neighbours (h_o for SPSP)


def init_orthogonal(net: nn.Module) -> None:
    """PPO's usual initialization, for both networks alike: orthogonal linear layers (gain
    sqrt 2), zero biases, a near-uniform initial policy (actor gain 0.01) and a unit-gain
    critic. Giving SPSP the same start as TRANSFER keeps the comparison about the networks."""
    for module in net.modules():
        if isinstance(module, nn.Linear):
            nn.init.orthogonal_(module.weight, math.sqrt(2))
            if module.bias is not None:
                nn.init.zeros_(module.bias)
    nn.init.orthogonal_(net.actor.weight, 0.01)
    nn.init.orthogonal_(net.critic.weight, 1.0)


def dense_interaction(h: Tensor, adjacency: Tensor, neighbours: Tensor | None) -> bool:
    """Whether the interaction slots are every agent in slot order (`Observation.dense`): the
    dense [B, n, n] forms apply, exactly today's arithmetic for K = 0 or K >= n."""
    return neighbours is None or adjacency.shape[-1] == h.shape[-2]


class SwarmPolicy(nn.Module):
    """Common interface of both networks (see the module docstring)."""

    config: NetworkConfig
    interaction_rounds: int

    def encode(self, obs: Observation) -> dict[str, Tensor]:
        raise NotImplementedError

    def interact(self, h: Tensor, neighbours: Tensor, mask: Tensor, round_: int) -> Tensor:
        """One interaction round: own h [*, H], neighbours' h [*, M, H] (self included), mask."""
        raise NotImplementedError

    def heads(self, h: Tensor) -> tuple[Tensor, Tensor]:
        return self.actor(h), self.critic(h).squeeze(-1)

    def semantic_loss(self, obs: Observation, encoded: dict[str, Tensor]) -> Tensor:
        return encoded["message"].new_zeros(())

    def interact_batched(
        self, h: Tensor, adjacency: Tensor, neighbours: Tensor | None = None
    ) -> Tensor:
        """All rounds for every agent at once: h [B, n, H], adjacency [B, n, S] over the
        interaction slots `neighbours` [B, n, S] (`Observation`); None, or S = n: slot j is
        agent j (the dense form).

        Equal to calling `interact` per agent with its neighbours' h; the networks override it
        with forms that project each agent once.
        """
        for round_ in range(self.interaction_rounds):
            if dense_interaction(h, adjacency, neighbours):
                keys = h.unsqueeze(1).expand(-1, h.shape[1], -1, -1)  # [B, n(i), n(j), H]
            else:
                keys = gather_rows(h, neighbours)  # [B, n, S, H]
            h = self.interact(h, keys, adjacency, round_)
        return h

    def check_slots(self, obs: Observation) -> None:
        """Refuse observations with more slots than this network's K: they were built without
        its topological neighbourhoods, and would give another policy than the one trained."""
        k = slot_limit(self.config.neighbours_k)
        widths = [e.shape[-2] for e, _ in obs.groups()] + [obs.adjacency.shape[-1]]
        if k is not None and max(widths) > k:
            raise ValueError(
                f"observations with {max(widths)} slots for a network with neighbours_k = {k}: "
                f"build them with neighbours_k={k}"
            )

    def command_weights(self) -> list[str]:
        """The state-dict names of the weights that read the remembered commands (the command
        columns of the layers that read the own state, COMMAND_LAYERS), for growing a policy's
        command memory (`--init-from`)."""
        return [
            f"{name}.weight"
            for name, module in self.named_modules()
            if name.rpartition(".")[2] in COMMAND_LAYERS and isinstance(module, nn.Linear)
        ]

    def forward(self, obs: Observation, with_semantic_loss: bool = False) -> PolicyOutput:
        self.check_slots(obs)
        encoded = self.encode(obs)
        h = self.interact_batched(encoded["message"], obs.adjacency, obs.neighbours)
        logits, value = self.heads(h)
        loss = self.semantic_loss(obs, encoded) if with_semantic_loss else logits.new_zeros(())
        return PolicyOutput(logits, value, loss, encoded["message"])


class SPSPNetwork(SwarmPolicy):
    """Semantic Perception Swarm Policy.

    Semantic perception: HGAT_d -> beta-VAE encoder (mu, log sigma^2 of K factors); HGAT_m ->
    mixture module (Z_m, K factors); h_o = ReLU(FC([Z_d, Z_m])). Interaction: one GAT over the
    h_o of the agents within D_I, with the agent's own skip term (see `GraphAttention`), gives
    h_c. Actor and critic read h_c.

    Z_d when acting is the posterior mean mu, in rollouts, in PPO updates and on robots alike:
    PPO's probability ratio needs the policy at update time to be the function that collected
    the data, and a sample would make pi depend on noise the buffer does not hold. The sample
    Z_d = mu + sigma * eps (reparameterization trick) feeds the decoder, whose loss L1 +
    beta * KL (eq. 4) trains the encoder through L_ds.
    """

    interaction_rounds = 1

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        h, k = config.hidden, config.factors
        # the order of the modules is the order of their initialization: kept, so that the
        # paper's network starts from the same parameters for the same seed
        c = config.command_memory
        self.hgat_disentangled = HeterogeneousGAT(h, config.entity_embedding, c)
        if config.mixture_module:
            self.hgat_mixture = HeterogeneousGAT(h, config.entity_embedding, c)
        self.mu = nn.Linear(h, k)
        self.logvar = nn.Linear(h, k)
        if config.mixture_module:
            self.mixture = nn.Sequential(nn.Linear(h, h), nn.ReLU(), nn.Linear(h, k))
        self.fuse = nn.Linear(2 * k if config.mixture_module else k, h)
        if config.semantic_skip:
            # a variant, not the paper: without it all the agent perceives reaches the
            # interaction GAT and the actor through the 2K numbers [Z_d, Z_m]
            self.skip = nn.Linear(h, h, bias=False)
        self.decoder = nn.LSTM(k, config.decoder_hidden, batch_first=True, bidirectional=True)
        self.reconstruct = nn.Linear(2 * config.decoder_hidden, config.entity_features)
        self.interaction = GraphAttention(h, h, skip=True)
        self.actor = nn.Linear(h, config.num_actions)
        self.critic = nn.Linear(h, 1)
        init_orthogonal(self)

    def encode(self, obs: Observation) -> dict[str, Tensor]:
        check_commands(obs, self.config.command_memory)
        h_d = self.hgat_disentangled(obs)
        mu, logvar = self.mu(h_d), self.logvar(h_d).clamp(-10.0, 10.0)
        encoded = {"z_disentangled": mu, "z_logvar": logvar}
        if self.config.mixture_module:
            h_m = self.hgat_mixture(obs)
            encoded["z_mixture"] = z_m = self.mixture(h_m)
            pre = self.fuse(torch.cat([mu, z_m], dim=-1))
        else:
            h_m, pre = h_d, self.fuse(mu)
        if self.config.semantic_skip:
            pre = pre + self.skip(h_m)
        encoded["message"] = F.relu(pre)  # h_o
        return encoded

    def interact(self, h: Tensor, neighbours: Tensor, mask: Tensor, round_: int) -> Tensor:
        return self.interaction(h, neighbours, mask)

    def interact_batched(
        self, h: Tensor, adjacency: Tensor, neighbours: Tensor | None = None
    ) -> Tensor:
        if dense_interaction(h, adjacency, neighbours):
            return self.interaction.forward_dense(h, adjacency)
        return self.interaction.forward_gathered(h, neighbours, adjacency)

    def semantic_loss(self, obs: Observation, encoded: dict[str, Tensor]) -> Tensor:
        """L_ds = L1(o, o_hat) + beta * KL(q(Z_d | o) || N(0, I)), over the agents present."""
        mu, logvar = encoded["z_disentangled"], encoded["z_logvar"]
        agents = obs.agent_mask
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        target, mask = entity_sequence(obs)
        return vae_loss(self, z[agents], mu[agents], logvar[agents], target[agents], mask[agents])


def vae_loss(
    net: SPSPNetwork, z: Tensor, mu: Tensor, logvar: Tensor, target: Tensor, mask: Tensor
) -> Tensor:
    """beta-VAE loss of P agents: z, mu, logvar [P, K]; target [P, M, F]; mask [P, M].

    The BiLSTM decoder reads Z_d at every position of the entity sequence and reconstructs each
    entity; L1 is the mean absolute error over the entities present, KL is summed over factors
    and averaged over agents.
    """
    if z.shape[0] == 0 or target.shape[1] == 0:
        return z.new_zeros(())
    l1_sum = fused.decoder_l1(z, target, mask, net.decoder, net.reconstruct)
    l1 = l1_sum / (mask.sum() * target.shape[-1]).clamp_min(1)
    kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()
    return l1 + net.config.beta * kl


class TransferNetwork(SwarmPolicy):
    """TRANSFER (Agarwal, Kumar & Sycara 2019), on the same observations.

    An agent encoder (own state) and an entity encoder (each entity's features plus a one-hot
    of its group); entity attention with the agent as the query; three rounds of inter-agent
    scaled dot-product attention within D_I, one set of weights shared by the rounds; policy and
    value heads; orthogonal initialization (`init_orthogonal`).
    """

    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        self.config = config
        self.interaction_rounds = config.rounds
        h = config.hidden
        self.agent_encoder = nn.Sequential(nn.Linear(config.self_features, h), nn.ReLU())
        c = config.command_memory  # the last c commands beside the own state (own_embedding)
        self.command_encoder = nn.Linear(2 * c, h, bias=False) if c else None
        self.entity_encoder = nn.Sequential(
            nn.Linear(config.entity_features + len(C.GROUPS), h), nn.ReLU()
        )
        self.entity_q, self.entity_k, self.entity_v = (nn.Linear(h, h) for _ in range(3))
        self.combine = nn.Sequential(nn.Linear(2 * h, h), nn.ReLU())
        self.agent_q, self.agent_k, self.agent_v = (nn.Linear(h, h) for _ in range(3))
        self.update = nn.Sequential(nn.Linear(2 * h, h), nn.ReLU())
        self.actor = nn.Linear(h, config.num_actions)
        self.critic = nn.Linear(h, 1)
        init_orthogonal(self)

    def encode(self, obs: Observation) -> dict[str, Tensor]:
        check_commands(obs, self.config.command_memory)
        agent = own_embedding(self.agent_encoder, self.command_encoder, obs)  # [B, n, H]
        return {"message": self.combine(torch.cat([agent, self._context(agent, obs)], -1))}

    def _context(self, agent: Tensor, obs: Observation) -> Tensor:
        """The entity attention, with the agent as the query, by the fused op
        (`spsp_policy.fused`), which never stores the [B, n, M, H] entity embeddings.

        Each entity is ReLU(W [e, tag_g] + b) of its features and its group's one-hot; the
        one-hot enters as a per-slot bias, its column of the encoder's weight: W [e, tag_g] + b
        = W_e e + (W_g + b). q . (W_k z + b_k) = (W_k^T q) . z + q . b_k, and the constant
        q . b_k cancels in the softmax; sum_j alpha_j (W_v z_j + b_v) = W_v (sum_j alpha_j z_j)
        + b_v sum_j alpha_j, and sum_j alpha_j is 1 (0 for an agent that sees nothing). Folding
        the projections onto the agent side computes the same attention without projecting
        every entity twice."""
        groups = obs.groups()
        linear, features = self.entity_encoder[0], self.config.entity_features
        tags = linear.weight[:, features:].T + linear.bias  # [G, H]
        bias = torch.cat(
            [tags[g].expand(e.shape[-2], -1) for g, (e, _) in enumerate(groups)], dim=0
        )  # [M, H]
        entities = torch.cat([e for e, _ in groups], dim=-2)
        mask = torch.cat([m for _, m in groups], dim=-1)
        scale = 1.0 / math.sqrt(self.config.hidden)
        query = (self.entity_q(agent) @ self.entity_k.weight) * scale  # W_k^T q, scaled
        pooled = fused.embed_attend(entities, mask, linear.weight[:, :features], bias, query)
        weight_sum = mask.any(-1, keepdim=True).to(pooled.dtype)  # sum_j alpha_j: 1, or 0
        return pooled @ self.entity_v.weight.T + weight_sum * self.entity_v.bias

    def interact(self, h: Tensor, neighbours: Tensor, mask: Tensor, round_: int) -> Tensor:
        scale = 1.0 / math.sqrt(self.config.hidden)
        scores = (self.agent_k(neighbours) @ self.agent_q(h).unsqueeze(-1)).squeeze(-1) * scale
        alpha = masked_softmax(scores, mask)
        message = (alpha.unsqueeze(-2) @ self.agent_v(neighbours)).squeeze(-2)
        return self.update(torch.cat([h, message], dim=-1))

    def interact_batched(
        self, h: Tensor, adjacency: Tensor, neighbours: Tensor | None = None
    ) -> Tensor:
        scale = 1.0 / math.sqrt(self.config.hidden)
        dense = dense_interaction(h, adjacency, neighbours)
        for _ in range(self.interaction_rounds):
            if dense:
                scores = self.agent_q(h) @ self.agent_k(h).transpose(-1, -2) * scale
                message = masked_softmax(scores, adjacency) @ self.agent_v(h)
            else:  # the same attention over the S gathered slots: O(n S), not O(n^2)
                keys = gather_rows(self.agent_k(h), neighbours)  # [B, n, S, H]
                scores = (keys @ self.agent_q(h).unsqueeze(-1)).squeeze(-1) * scale
                alpha = masked_softmax(scores, adjacency)
                values = gather_rows(self.agent_v(h), neighbours)
                message = (alpha.unsqueeze(-2) @ values).squeeze(-2)
            h = self.update(torch.cat([h, message], dim=-1))
        return h


METHODS: dict[str, tuple[type[SwarmPolicy], dict[str, Any]]] = {
    "spsp": (SPSPNetwork, {}),  # the paper's network
    "transfer": (TransferNetwork, {}),
    # variants of SPSP for the ablations of RESULTS.md, each its own method with its own weights
    "spsp-k16": (SPSPNetwork, {"factors": 16}),
    "spsp-k32": (SPSPNetwork, {"factors": 32}),
    "spsp-skip": (SPSPNetwork, {"semantic_skip": True}),
    "spsp-nomix": (SPSPNetwork, {"mixture_module": False}),
    # for real robots (issue 33): spsp-skip's network on K topological neighbourhoods (8 unless
    # a run says otherwise, METHOD_DEFAULTS), so a sample's cost and a robot's traffic stop
    # growing with the swarm; trained under latency, with its last 2 commands beside its own
    # state (a delayed command still acts)
    "spsp-rt": (SPSPNetwork, {"semantic_skip": True, "command_memory": 2}),
}
# what a method starts from where a run gives no value (`--neighbours-k`): K sets no parameter,
# so a policy trained with one K can start a run with another (the file records its K)
METHOD_DEFAULTS: dict[str, dict[str, Any]] = {"spsp-rt": {"neighbours_k": 8}}


def build_network(config: NetworkConfig) -> SwarmPolicy:
    if config.method not in METHODS:
        raise ValueError(f"unknown method {config.method!r}; choose one of {sorted(METHODS)}")
    network, variant = METHODS[config.method]
    differs = {k: v for k, v in variant.items() if getattr(config, k) != v}
    if differs:
        raise ValueError(f"method {config.method!r} needs {variant}, the config has other values")
    return network(config)
