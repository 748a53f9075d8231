"""Cost linear in the team: the attention critic and imagination of a subset of agents per start."""

import pytest
import torch as th
from torch.utils.flop_counter import FlopCounterMode

from sb3_clwpo import CLWPO
from sb3_clwpo.clwpo.imagination import ImaginationStart, imagination_actor_loss, imagine, imagined_agents
from sb3_clwpo.common.attention_critic import TeamAttentionCritic, make_critic
from sb3_clwpo.common.soft_actor_critic import JointCritic
from tests.conftest import TINY_CLWPO, tiny_env


def _inputs(n: int, feature_dim: int, batch: int = 6, n_actions: int = 3) -> tuple[th.Tensor, th.Tensor]:
    gen = th.Generator().manual_seed(n)
    state = th.randn(batch, n * feature_dim, generator=gen)
    actions = th.nn.functional.one_hot(th.randint(0, n_actions, (batch, n), generator=gen), n_actions).float()
    return state, actions


def test_attention_critic_reads_teammates_but_not_its_own_action_slot() -> None:
    n, feature_dim = 4, 10
    critic = TeamAttentionCritic(n, feature_dim, 3, 3, [32, 32])
    state, actions = _inputs(n, feature_dim)
    out = critic(state, actions)
    assert len(out) == 2 and all(q.shape == (6, n, 3) for q in out)
    changed = actions.clone()
    changed[:, 0] = changed[:, 0].roll(1, dims=-1)  # agent 0 takes another action
    out_changed = critic(state, changed)
    for q, q_changed in zip(out, out_changed, strict=True):
        # Discrete critics give a value per own action, so agent 0's row ignores its own entry ...
        th.testing.assert_close(q[:, 0], q_changed[:, 0])
        # ... while every teammate's row reads it.
        assert float((q[:, 1:] - q_changed[:, 1:]).abs().max()) > 1e-4
    # Agent 0's values depend on a teammate's features through the attention, and on its own.
    features = state.clone().requires_grad_(True)
    critic(features, actions)[0][:, 0].sum().backward()
    assert features.grad is not None
    grad = features.grad.view(6, n, feature_dim)
    assert float(grad[:, 0].abs().sum()) > 0 and float(grad[:, 2].abs().sum()) > 0


def test_attention_critic_continuous_own_action_and_a_team_of_one() -> None:
    critic = TeamAttentionCritic(3, 8, 2, 1, [16])
    state = th.randn(5, 3 * 8)
    actions = th.rand(5, 3, 2) * 2 - 1
    base = critic(state, actions, own_actions=actions)[0]
    other_own = critic(state, actions, own_actions=-actions)[0]
    assert base.shape == (5, 3, 1)
    assert float((base - other_own).abs().max()) > 1e-4  # the own action enters its own slot
    alone = TeamAttentionCritic(1, 8, 3, 3, [16])
    values = alone(th.randn(4, 8), th.zeros(4, 1, 3))[0]
    assert values.shape == (4, 1, 3) and bool(th.isfinite(values).all())


def test_make_critic_names_the_choices() -> None:
    assert isinstance(make_critic("joint", 3, 8, 3, 3, [16]), JointCritic)
    assert isinstance(make_critic("attention", 3, 8, 3, 3, [16]), TeamAttentionCritic)
    with pytest.raises(ValueError, match=r"critic_type must be one of \('attention', 'joint'\), got 'mean'"):
        make_critic("mean", 3, 8, 3, 3, [16])


def _flops(function, *args) -> int:  # type: ignore[no-untyped-def]
    with FlopCounterMode(display=False) as counter:
        function(*args)
    return counter.get_total_flops()


@pytest.mark.parametrize("critic_type", ["attention", "joint"])
def test_critic_flops_against_the_team_size(critic_type: str) -> None:
    # The package's default feature width (h + s + e = 128 + 32 + 128) and heads.
    feature_dim, ratios = 288, {}
    flops = {}
    for n in (5, 20):
        critic = make_critic(critic_type, n, feature_dim, 3, 3, [128, 128])
        flops[n] = _flops(critic, *_inputs(n, feature_dim, batch=8))
    ratios[critic_type] = flops[20] / flops[5]
    if critic_type == "attention":
        assert ratios[critic_type] <= 4.5  # 4 is linear; the n^2 attention scores add a little
    else:
        assert ratios[critic_type] >= 12  # the joint critic's n^2


def test_imagined_agents_are_all_or_distinct_random_ones() -> None:
    th.testing.assert_close(imagined_agents(3, 4, None, th.device("cpu")), th.arange(4).expand(3, -1))
    th.testing.assert_close(imagined_agents(3, 4, 6, th.device("cpu")), th.arange(4).expand(3, -1))
    th.manual_seed(0)
    subset = imagined_agents(200, 20, 5, th.device("cpu"))
    assert subset.shape == (200, 5)
    assert all(len(set(row.tolist())) == 5 for row in subset)
    assert set(subset.flatten().tolist()) == set(range(20))  # every agent gets starts


@pytest.fixture(scope="module")
def filled() -> CLWPO:
    model = CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "learning_starts": 200, "seed": 0})
    model.learn(200)  # random play: the buffer holds windows, no update yet
    return model


def _start(model: CLWPO, n_starts: int = 4) -> ImaginationStart:
    th.manual_seed(3)
    data = model.replay_buffer.sample(n_starts, seq_len=2)  # type: ignore[call-arg]
    post, _ = model.posterior(data)
    return ImaginationStart(post.policy_global[:, 0], post.hidden[:, 0], post.local_mean[:, 0], post.embed[:, 0])


def test_subset_imagination_is_each_agents_own_trajectory(filled: CLWPO) -> None:
    policy, start = filled.policy, _start(filled)
    agents = th.tensor([[3, 1], [0, 4], [2, 3], [4, 0]])
    horizons = th.tensor([1, 2, 3, 2, 1])
    imagination = imagine(policy, start, horizons, 0.99, 0.95, agents)
    assert imagination.features.shape[:4] == (4, 4, 2, 5)
    assert imagination.returns.shape == imagination.entropy.shape == (3, 4, 2)
    th.testing.assert_close(imagination.agents, agents)
    # Each trajectory stops at its own agent's horizon.
    th.testing.assert_close(imagination.mask.sum(0), horizons[agents].float())
    # The entropy weight of each trajectory is its own agent's: only agent 4's trajectories change here.
    ent_coef = th.zeros(5)
    base = imagination_actor_loss(imagination, ent_coef).item()
    ent_coef[4] = 1.0
    own_4 = (imagination.agents == 4).float() * imagination.mask * imagination.weights
    expected = base - float((own_4 * imagination.entropy).sum() / imagination.mask.sum())
    assert imagination_actor_loss(imagination, ent_coef).item() == pytest.approx(expected, rel=1e-5, abs=1e-6)


def test_subset_imagination_trains_only_the_imagined_agents_actors(filled: CLWPO) -> None:
    policy, start = filled.policy, _start(filled)
    policy.actor.zero_grad()
    agents = th.tensor([[1], [1], [3], [1]])
    imagination_actor_loss(imagine(policy, start, th.full((5,), 2), 0.99, 0.95, agents), th.full((5,), 0.1)).backward()
    first = policy.actor[0]
    grad = first.weight.grad
    assert grad is not None and grad.shape[0] == 5  # per-agent weights
    per_agent = grad.abs().flatten(1).sum(1)
    assert float(per_agent[1]) > 0 and float(per_agent[3]) > 0
    assert float(per_agent[0]) == 0 and float(per_agent[2]) == 0 and float(per_agent[4]) == 0
    policy.actor.zero_grad()


def test_n_imagined_bounds_the_trajectories_per_start(filled: CLWPO, monkeypatch: pytest.MonkeyPatch) -> None:
    seen = []
    original = imagine

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        result = original(*args, **kwargs)
        seen.append(result.agents)
        return result

    monkeypatch.setattr("sb3_clwpo.clwpo.clwpo.imagine", spy)
    data = filled.replay_buffer.sample(2, seq_len=TINY_CLWPO["seq_len"])  # type: ignore[call-arg]
    for n_imagined, width in ((None, 5), (5, 5), (2, 2)):
        filled.n_imagined = n_imagined
        post, _ = filled.posterior(data)
        imagined = filled._imagine(post, data, th.full((5,), 2))
        assert seen[-1].shape[1] == width
        assert imagined.mask.shape[-1] == width
    filled.n_imagined = 5
    with pytest.raises(ValueError, match="n_imagined"):
        CLWPO("CnnPolicy", tiny_env(), **{**TINY_CLWPO, "n_imagined": 0})


@pytest.mark.parametrize("algo", ["masac", "clwpo"])
def test_a_save_from_before_the_attention_critic_loads_its_joint_critic(algo: str, tiny_kwargs, tmp_path) -> None:
    from sb3_clwpo import MASAC

    model_class = {"masac": MASAC, "clwpo": CLWPO}[algo]
    kwargs = tiny_kwargs(model_class)
    env = tiny_env(n_envs=1)
    fresh = model_class("CnnPolicy", env, **kwargs)
    assert fresh.policy_kwargs["critic_type"] == "attention"  # recorded, so its save loads as attention
    fresh.save(tmp_path / "fresh")
    assert isinstance(model_class.load(tmp_path / "fresh", env=env).policy.critic, TeamAttentionCritic)
    kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "critic_type": "joint"}
    old = model_class("CnnPolicy", env, **kwargs)
    del old.policy_kwargs["critic_type"]  # what a save from before the setting holds
    old.save(tmp_path / "old")
    loaded = model_class.load(tmp_path / "old", env=env)
    assert isinstance(loaded.policy.critic, JointCritic)
    obs = env.reset()
    th.testing.assert_close(loaded.policy.critic.q_networks[0][0].weight, old.policy.critic.q_networks[0][0].weight)
    np_actions = loaded.predict(obs, deterministic=True)[0]
    assert np_actions.shape[0] == obs.shape[0]


def test_a_shared_actor_tells_the_agents_apart_by_their_id() -> None:
    model = CLWPO("CnnPolicy", tiny_env(n_envs=1), **{**TINY_CLWPO, "policy_kwargs": {
        **TINY_CLWPO["policy_kwargs"], "share_agent_params": True}})  # fmt: skip
    policy = model.policy
    assert policy.actor[0].weight.shape[0] == 1  # one set of weights
    same = th.randn(1, 1, policy.representation.feature_dim).expand(3, 5, -1)  # every agent sees the same features
    params = policy.actor_params(same)
    assert float((params[:, 0] - params[:, 1]).abs().max()) > 1e-4
    th.testing.assert_close(params[0], params[2])
