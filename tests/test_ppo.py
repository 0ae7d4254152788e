"""SyncFreePPO against rsl_rl's PPO: the same rollout in, the same parameters, learning rate and
losses out; checkpoints interchangeable."""

from __future__ import annotations

import copy

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from wbpose.ppo import SyncFreePPO

ENVS, STEPS, OBS, ACT = 64, 8, 10, 4
GROUPS = {"actor": ["policy"], "critic": ["policy"]}


def _obs(n=ENVS):
    return TensorDict({"policy": torch.randn(n, OBS)}, batch_size=[n])


def _models():
    torch.manual_seed(0)
    obs = _obs()
    actor = MLPModel(obs, GROUPS, "actor", ACT, hidden_dims=[32, 32], obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 0.5})
    critic = MLPModel(obs, GROUPS, "critic", 1, hidden_dims=[32, 32], obs_normalization=True)
    return actor, critic


def _algorithm(cls, actor, critic, device="cpu", **kwargs):
    storage = RolloutStorage("rl", ENVS, STEPS, _obs().to(device), [ACT], device=device)
    return cls(copy.deepcopy(actor), copy.deepcopy(critic), storage, num_mini_batches=2,
               num_learning_epochs=3, device=device, **kwargs)


def _rollout(alg, seed, obs_scale=1.0):
    """A rollout with rewards that reward the first action component: a real policy gradient."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    dev = alg.device
    with torch.inference_mode():
        for _ in range(STEPS):
            obs = TensorDict({"policy": obs_scale * torch.randn(ENVS, OBS, generator=gen)},
                             batch_size=[ENVS]).to(dev)
            actions = alg.act(obs)
            rewards = actions[:, 0] + 0.1 * torch.randn(ENVS, generator=gen).to(dev)
            dones = (torch.rand(ENVS, generator=gen) < 0.05).to(dev)
            alg.process_env_step(obs, rewards, dones, {"time_outs": torch.zeros(ENVS, device=dev)})
        alg.compute_returns(TensorDict({"policy": torch.randn(ENVS, OBS, generator=gen)}, batch_size=[ENVS]).to(dev))


def _update(alg, seed, obs_scale=1.0):
    _rollout(alg, seed, obs_scale)
    torch.manual_seed(seed + 1000)  # the mini-batch shuffle
    return alg.update()


def _params(alg):
    """Actor and critic parameters as one flat vector."""
    return torch.cat([p.detach().flatten() for p in [*alg.actor.parameters(), *alg.critic.parameters()]])


CUDA = pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                     reason="the fused Adam on CUDA needs a GPU"))


@pytest.mark.slow
@pytest.mark.parametrize("device", ["cpu", CUDA])
@pytest.mark.parametrize("desired_kl", [1.0, 1e-4])
def test_sync_free_update_matches_rsl_rl(desired_kl, device):
    """desired_kl 1e-4: the KL exceeds twice the target, so the learning rate falls within the
    update; 1.0: it rises to the 1e-2 cap. Both paths of the device-side schedule are compared."""
    actor, critic = _models()
    ref = _algorithm(PPO, actor, critic, device, desired_kl=desired_kl)
    fast = _algorithm(SyncFreePPO, actor, critic, device, desired_kl=desired_kl)
    assert isinstance(fast.optimizer.param_groups[0]["lr"], torch.Tensor)
    before = _params(ref)
    for it in range(3):
        ref_losses = _update(ref, it)
        fast_losses = _update(fast, it)
        assert fast.learning_rate == pytest.approx(ref.learning_rate, rel=1e-6)
        for key in ("value", "surrogate", "entropy"):
            assert fast_losses[key] == pytest.approx(ref_losses[key], rel=1e-4, abs=1e-6)
    assert ref.learning_rate != pytest.approx(1e-3)  # the schedule moved it
    moved = (_params(ref) - before).abs().max()
    assert moved > 1e-3
    assert torch.allclose(_params(fast), _params(ref), atol=1e-5 * float(moved) + 1e-6, rtol=1e-4)


@pytest.mark.slow
def test_the_update_reports_the_kl_its_schedule_reads():
    """update()['kl']: the mean KL between the rollout's policy and each mini-batch's, which the
    adaptive rule compares with desired_kl (rsl_rl logs no KL): zero for a step that moves
    nothing, larger for a larger step. With desired_kl far below it, the rule lowers the rate
    at every mini-batch but the first (which starts at the rollout's policy: KL 0)."""
    actor, critic = _models()
    kls = {}
    for lr in (1e-12, 1e-3, 1e-2):
        alg = _algorithm(SyncFreePPO, actor, critic, schedule="fixed", learning_rate=lr)
        kls[lr] = _update(alg, 0)["kl"]
    assert 0 <= kls[1e-12] < 1e-9 and kls[1e-2] > kls[1e-3] > 1e-6
    alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=1e-7)  # every mini-batch far above it
    assert _update(alg, 0)["kl"] > 2e-7
    per_update = alg.num_learning_epochs * alg.num_mini_batches
    assert alg.learning_rate == pytest.approx(max(1e-5, 1e-3 / 1.5 ** (per_update - 1)), rel=1e-5)


def test_checkpoints_cross_load():
    actor, critic = _models()
    fast = _algorithm(SyncFreePPO, actor, critic, desired_kl=1e-4)
    _update(fast, 0)
    saved = fast.save()
    group = saved["optimizer_state_dict"]["param_groups"][0]
    assert isinstance(group["lr"], float) and group["lr"] == pytest.approx(fast.learning_rate)

    ref = _algorithm(PPO, actor, critic, desired_kl=1e-4)
    ref.load(copy.deepcopy(saved), None, True)  # rsl_rl's PPO reads ours
    assert ref.learning_rate == pytest.approx(fast.learning_rate)
    again = _algorithm(SyncFreePPO, actor, critic, desired_kl=1e-4)
    again.load(copy.deepcopy(ref.save()), None, True)  # and ours reads rsl_rl's
    assert float(again.optimizer.param_groups[0]["lr"]) == pytest.approx(fast.learning_rate)
    assert again.optimizer.param_groups[0]["fused"] is True
    # both continue identically from the same state
    torch.testing.assert_close(_params(again), _params(ref))
    _update(ref, 1)
    _update(again, 1)
    assert again.learning_rate == pytest.approx(ref.learning_rate, rel=1e-6)
    torch.testing.assert_close(_params(again), _params(ref), atol=1e-5, rtol=1e-4)


def test_recurrent_or_other_optimisers_take_rsl_rl_update():
    actor, critic = _models()
    alg = _algorithm(SyncFreePPO, actor, critic, optimizer="sgd")
    assert not alg._fast and not isinstance(alg.optimizer, torch.optim.Adam)
    losses = _update(alg, 0)
    assert set(losses) >= {"value", "surrogate", "entropy"}


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")
@pytest.mark.parametrize("critic_lr", [None, 3e-3])
@pytest.mark.parametrize("desired_kl", [1.0, 1e-4])
def test_cuda_graph_update_matches_eager(desired_kl, critic_lr):
    """The captured mini-batch update (3 eager warm-ups, capture at the 4th of 6, then replays)
    gives the eager update's parameters, learning rate and losses; a load captures again. With
    a critic rate of its own, the graph's second parameter group reads it."""
    actor, critic = _models()
    eager = _algorithm(SyncFreePPO, actor, critic, "cuda", desired_kl=desired_kl, critic_learning_rate=critic_lr)
    graph = _algorithm(SyncFreePPO, actor, critic, "cuda", desired_kl=desired_kl, cuda_graph=True,
                       critic_learning_rate=critic_lr)
    assert graph.cuda_graph and not eager.cuda_graph
    for it in range(3):
        eager_losses = _update(eager, it)
        graph_losses = _update(graph, it)
        assert graph._graph is not None
        assert graph.learning_rate == pytest.approx(eager.learning_rate, rel=1e-6)
        for key in ("value", "surrogate", "entropy"):
            assert graph_losses[key] == pytest.approx(eager_losses[key], rel=1e-4, abs=1e-6)
    torch.testing.assert_close(_params(graph), _params(eager), atol=1e-5, rtol=1e-4)
    saved = graph.save()
    assert saved["optimizer_state_dict"]["param_groups"][0]["capturable"] is False
    graph.load(copy.deepcopy(saved), None, True)
    assert graph._graph is None
    eager.load(copy.deepcopy(saved), None, True)
    _update(graph, 5)
    _update(eager, 5)
    torch.testing.assert_close(_params(graph), _params(eager), atol=1e-5, rtol=1e-4)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")
def test_a_new_entropy_bonus_reaches_the_captured_update():
    """The captured update holds the entropy coefficient as a constant: after set_entropy_coef
    it captures again and gives the eager update's parameters at the new coefficient."""
    actor, critic = _models()
    eager = _algorithm(SyncFreePPO, actor, critic, "cuda", desired_kl=1.0)
    graph = _algorithm(SyncFreePPO, actor, critic, "cuda", desired_kl=1.0, cuda_graph=True)
    for it in range(3):
        _update(eager, it)
        _update(graph, it)
    assert graph._graph is not None
    for alg in (eager, graph):
        alg.set_entropy_coef(0.5)  # large enough that a stale coefficient shows in the parameters
    assert graph._graph is None
    for it in range(3, 6):
        _update(eager, it)
        _update(graph, it)
    assert graph._graph is not None
    torch.testing.assert_close(_params(graph), _params(eager), atol=1e-5, rtol=1e-4)


GRAPH = pytest.param("cuda", True, marks=pytest.mark.skipif(not torch.cuda.is_available(),
                                                           reason="CUDA graphs need a GPU"))


@pytest.mark.slow
@pytest.mark.parametrize(("device", "graph"), [("cpu", False), pytest.param("cuda", False, marks=CUDA.marks), GRAPH])
def test_a_frozen_actor_stays_while_the_critic_learns_then_starts_as_a_fresh_adam(device, graph):
    """freeze_actor(2): two updates move the critic alone and hold the learning rate (desired_kl
    1.0 would raise it); the third moves the actor from a learning rate restarted at 1e-5, and
    its Adam step count starts from zero (one update's mini-batches) while the critic's counts
    all three. With the CUDA graph the
    capture happens while frozen: the unfreezing must reach the replayed graph."""
    actor, critic = _models()
    alg = _algorithm(SyncFreePPO, actor, critic, device, desired_kl=1.0, cuda_graph=graph)
    assert alg.cuda_graph == graph
    alg.freeze_actor(2)
    start_actor = [p.detach().clone() for p in alg.actor.parameters()]
    start_critic = torch.cat([p.detach().flatten() for p in alg.critic.parameters()])
    for it in range(2):
        _update(alg, it)
        # held, then restarted at the floor as the warm-up ends
        assert alg.learning_rate == pytest.approx(1e-3 if it == 0 else 1e-5)
        for p, p0 in zip(alg.actor.parameters(), start_actor):
            torch.testing.assert_close(p.detach(), p0, rtol=0, atol=0)
    assert not alg.actor_frozen
    assert (torch.cat([p.detach().flatten() for p in alg.critic.parameters()]) - start_critic).abs().max() > 1e-3
    _update(alg, 2)
    moved = max(float((p.detach() - p0).abs().max()) for p, p0 in zip(alg.actor.parameters(), start_actor))
    assert moved > 5e-5
    per_update = alg.num_learning_epochs * alg.num_mini_batches
    # restarted at the schedule's floor, then raised 1.5x per mini-batch (desired_kl 1.0)
    assert 1e-5 * 1.5 ** (per_update - 1) * 0.999 < alg.learning_rate < 1e-5 * 1.5 ** per_update * 1.001
    actor_steps = {float(alg.optimizer.state[p]["step"]) for p in alg.actor.parameters()}
    critic_steps = {float(alg.optimizer.state[p]["step"]) for p in alg.critic.parameters()}
    assert actor_steps == {float(per_update)} and critic_steps == {float(3 * per_update)}


def test_freeze_actor_refuses_rsl_rl_update_and_negative_counts():
    actor, critic = _models()
    with pytest.raises(ValueError, match="SyncFreePPO's own update"):
        _algorithm(SyncFreePPO, actor, critic, optimizer="sgd").freeze_actor(3)
    with pytest.raises(ValueError, match=">= 0"):
        _algorithm(SyncFreePPO, actor, critic).freeze_actor(-1)


@pytest.mark.slow
@pytest.mark.parametrize("device", ["cpu", CUDA])
def test_a_critic_rate_of_its_own_trains_the_critic_at_it_and_the_actor_as_before(device):
    """critic_learning_rate=1e-3 with the shared rate at the schedule's floor (a resumed run at a
    small std): the actor's parameters and learning rate come out exactly as with one shared
    rate (its loss, gradient clipping and Adam are its own), the critic moves far more than at
    the floor, and its rate stays 1e-3 whatever the KL rule does to the actor's."""
    actor, critic = _models()
    shared = _algorithm(SyncFreePPO, actor, critic, device, desired_kl=1e-4, learning_rate=1e-5)
    own = _algorithm(SyncFreePPO, actor, critic, device, desired_kl=1e-4, learning_rate=1e-5,
                     critic_learning_rate=1e-3)
    assert shared.critic_learning_rate is None and len(shared.optimizer.param_groups) == 1
    assert own.critic_learning_rate == pytest.approx(1e-3) and len(own.optimizer.param_groups) == 2
    n_actor = sum(p.numel() for p in own.actor.parameters())
    start = _params(own)
    _update(shared, 0)
    _update(own, 0)  # the same rollout: the critic has not differed yet
    assert own.learning_rate == pytest.approx(shared.learning_rate, rel=1e-6)
    torch.testing.assert_close(_params(own)[:n_actor], _params(shared)[:n_actor], rtol=0, atol=0)
    moved_own = float((_params(own) - start)[n_actor:].abs().max())
    moved_shared = float((_params(shared) - start)[n_actor:].abs().max())
    assert moved_own > 20 * moved_shared > 0
    _update(own, 1)  # the actor's rate has moved with the KL; the critic's has not
    assert float(own.optimizer.param_groups[1]["lr"]) == pytest.approx(1e-3)
    assert own.learning_rate != pytest.approx(1e-3)


@pytest.mark.slow
def test_a_critic_rate_of_its_own_keeps_rsl_rl_checkpoints():
    """Saved as rsl_rl's one group at the actor's rate, which rsl_rl's PPO loads; loaded back
    (from ours or rsl_rl's) into two groups that go on exactly as the algorithm that saved it."""
    actor, critic = _models()
    own = _algorithm(SyncFreePPO, actor, critic, desired_kl=1e-4, critic_learning_rate=3e-3)
    _update(own, 0)
    saved = own.save()
    groups = saved["optimizer_state_dict"]["param_groups"]
    assert len(groups) == 1 and groups[0]["lr"] == pytest.approx(own.learning_rate)
    assert groups[0]["params"] == list(range(len(list(own.actor.parameters())) + len(list(own.critic.parameters()))))
    ref = _algorithm(PPO, actor, critic, desired_kl=1e-4)
    ref.load(copy.deepcopy(saved), None, True)
    agains = []
    for source in (saved, ref.save()):
        again = _algorithm(SyncFreePPO, actor, critic, desired_kl=1e-4, critic_learning_rate=3e-3)
        again.load(copy.deepcopy(source), None, True)
        assert [float(g["lr"]) for g in again.optimizer.param_groups] == pytest.approx([own.learning_rate, 3e-3])
        assert all(isinstance(g["lr"], torch.Tensor) for g in again.optimizer.param_groups)
        agains.append(again)
    for alg in (own, *agains):
        _update(alg, 1)
    for again in agains:
        torch.testing.assert_close(_params(again), _params(own), rtol=0, atol=0)


def test_a_critic_rate_of_its_own_refuses_what_cannot_take_it():
    from wbpose.agents import AgentCfg
    from wbpose.errors import ConfigError

    actor, critic = _models()
    with pytest.raises(ValueError, match="SyncFreePPO's own update"):
        _algorithm(SyncFreePPO, actor, critic, optimizer="sgd", critic_learning_rate=1e-3)
    with pytest.raises(ValueError, match="must be > 0"):
        _algorithm(SyncFreePPO, actor, critic, critic_learning_rate=0.0)
    with pytest.raises(ValueError, match="takes no other critic_lr"):
        _algorithm(SyncFreePPO, actor, critic, critic_learning_rate=1e-3).freeze_actor(2, critic_lr=1e-3)
    cfg = AgentCfg()
    assert "critic_learning_rate" not in cfg.to_rsl_rl()["algorithm"]  # None: rsl_rl's one rate
    cfg.algorithm.critic_learning_rate = 1e-4
    assert cfg.to_rsl_rl()["algorithm"]["critic_learning_rate"] == pytest.approx(1e-4)
    cfg.algorithm.class_name = "PPO"
    with pytest.raises(ConfigError, match="critic_learning_rate needs agent.algorithm.class_name"):
        cfg.to_rsl_rl()


@pytest.mark.slow
def test_a_std_floor_from_the_agent_config_holds_the_std_the_actor_draws_with():
    """agent.actor.min_std=0.3 with an init_std of 0.1: the actor draws with std 0.3 from the
    start, the export's action_std reads 0.3, and updates leave the std parameter where it was
    (no gradient below the floor); without the floor the same updates move it."""
    from wbpose.agents import AgentCfg
    from wbpose.errors import ConfigError
    from wbpose.rl import action_std

    def actor_from(cfg):
        model = dict(cfg.to_rsl_rl()["actor"])
        del model["class_name"]
        torch.manual_seed(0)
        return MLPModel(_obs(), GROUPS, "actor", ACT, **{**model, "hidden_dims": [32, 32]})

    cfg = AgentCfg()
    cfg.actor.init_std, cfg.actor.min_std = 0.1, 0.3
    floored = actor_from(cfg)
    assert action_std(floored) == pytest.approx([0.3] * ACT)
    with torch.no_grad():
        floored.distribution.update(torch.zeros(ENVS, ACT))
    assert torch.allclose(floored.distribution.std, torch.full((ENVS, ACT), 0.3))
    cfg.actor.min_std = None
    free = actor_from(cfg)
    assert action_std(free) == pytest.approx([0.1] * ACT)
    _, critic = _models()
    for actor, moves in ((floored, False), (free, True)):
        alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01)
        before = alg.actor.distribution.std_param.detach().clone()
        for seed in range(3):
            _update(alg, seed)
        assert bool((alg.actor.distribution.std_param != before).any()) == moves
        if not moves:
            assert action_std(alg.actor) == pytest.approx([0.3] * ACT)
    for bad, message in ((("actor", 0.0), "agent.actor.min_std=0.0: must be > 0"),
                         (("critic", 0.1), "agent.critic has no action std")):
        cfg = AgentCfg()
        setattr(getattr(cfg, bad[0]), "min_std", bad[1])
        with pytest.raises(ConfigError, match=message):
            cfg.to_rsl_rl()


def test_cuda_graph_is_off_on_the_cpu():
    actor, critic = _models()
    alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01, cuda_graph=True)
    assert not alg.cuda_graph
    _update(alg, 0)
    assert alg._graph is None


def test_the_agent_config_asks_for_the_graph_only_of_sync_free_ppo():
    from wbpose.agents import AgentCfg
    from wbpose.errors import ConfigError

    cfg = AgentCfg()
    assert cfg.to_rsl_rl()["algorithm"]["cuda_graph"] is True  # the default, where it can run
    cfg.algorithm.cuda_graph = False
    assert cfg.to_rsl_rl()["algorithm"]["cuda_graph"] is False
    cfg.algorithm.class_name, cfg.algorithm.cuda_graph = "PPO", True
    assert "cuda_graph" not in cfg.to_rsl_rl()["algorithm"]  # rsl_rl's PPO would reject the key
    cfg.algorithm.class_name = "wbpose.ppo:NoSuchPPO"
    with pytest.raises(ConfigError, match="NoSuchPPO"):
        cfg.to_rsl_rl()


def _rank_worker(rank: int, world: int, init_file: str, out: str) -> None:
    """One rank of a 2-process gloo run: rsl_rl's PPO and SyncFreePPO, each with multi_gpu_cfg,
    on this rank's own rollouts; both write their parameters and learning rates."""
    import torch.distributed as dist
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=world)
    try:
        actor, critic = _models()  # the same initial weights on every rank
        cfg = {"global_rank": rank, "world_size": world}
        algs = {name: _algorithm(cls, actor, critic, desired_kl=1e-3, multi_gpu_cfg=cfg)
                for name, cls in (("ref", PPO), ("fast", SyncFreePPO))}
        for it in range(2):
            for alg in algs.values():
                # each rank its own data, rank 1's observations 10x wider: alone, the ranks' KL
                # rules would move the learning rate differently (0.3e-3 vs 0.67e-3 after 2 updates)
                _update(alg, 100 * rank + it, 1.0 + 9.0 * rank)
        torch.save({name: (_params(alg), alg.learning_rate) for name, alg in algs.items()},
                   f"{out}/rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_ranks_stay_in_step_and_match_rsl_rl(tmp_path):
    """Two CPU processes (gloo): gradients and the KL are averaged over ranks, so every rank ends
    with the same parameters and learning rate, and those of rsl_rl's multi-GPU PPO."""
    import torch.multiprocessing as mp
    mp.spawn(_rank_worker, args=(2, str(tmp_path / "init"), str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    for name in ("ref", "fast"):
        torch.testing.assert_close(r0[name][0], r1[name][0])
        assert r0[name][1] == r1[name][1]
    torch.testing.assert_close(r0["fast"][0], r0["ref"][0], atol=1e-5, rtol=1e-4)
    assert r0["fast"][1] == pytest.approx(r0["ref"][1], rel=1e-6)


def test_freeze_actor_of_zero_updates_restarts_only_the_learning_rate():
    actor, critic = _models()
    alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01)
    alg.freeze_actor(0)
    assert not alg.actor_frozen and alg.learning_rate == pytest.approx(1e-5)
    before = _params(alg)
    _update(alg, 0)
    assert (_params(alg) - before)[: sum(p.numel() for p in alg.actor.parameters())].abs().max() > 0  # actor learns
    fixed = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01, schedule="fixed")
    fixed.freeze_actor(0)
    assert fixed.learning_rate == pytest.approx(1e-3)  # a fixed schedule keeps its rate


def test_a_warm_up_at_its_own_learning_rate_moves_the_critic_where_the_floor_would_not():
    """freeze_actor(1, critic_lr=1e-3) on an algorithm whose schedule sits at the floor (a resumed
    run): the warm-up update trains the critic at 1e-3, the actor not at all, and the schedule
    then restarts at the floor; the same update at the floor's 1e-5 moves the critic ~100x less."""
    actor, critic = _models()
    moved = {}
    for lr in (None, 1e-3):
        alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01, learning_rate=1e-5)
        alg.freeze_actor(1, critic_lr=lr)
        assert alg.learning_rate == pytest.approx(lr or 1e-5)
        start = _params(alg)
        _update(alg, 0)
        n_actor = sum(p.numel() for p in alg.actor.parameters())
        diff = (_params(alg) - start).abs()
        assert diff[:n_actor].max() == 0 and not alg.actor_frozen
        assert alg.learning_rate == pytest.approx(1e-5)
        moved[lr] = float(diff[n_actor:].max())
    assert moved[1e-3] > 20 * moved[None] > 0
    with pytest.raises(ValueError, match="critic_lr must be > 0"):
        _algorithm(SyncFreePPO, actor, critic).freeze_actor(1, critic_lr=0.0)


@pytest.mark.slow
def test_a_checkpoint_inside_the_warm_up_resumes_inside_it():
    """Saved after 1 of 3 frozen updates: the loaded algorithm has 2 left, then frees the actor
    from the restarted learning rate; a checkpoint after the warm-up carries none."""
    actor, critic = _models()
    alg = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01)
    alg.freeze_actor(3, restart_lr=2e-5)
    _update(alg, 0)
    saved = copy.deepcopy(alg.save())
    assert saved["actor_warmup"] == {"updates": 2, "restart_lr": 2e-5}
    again = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01)
    again.load(saved, None, True)
    assert again.actor_frozen
    before = [p.detach().clone() for p in again.actor.parameters()]
    _update(again, 1)
    assert again.actor_frozen and all(torch.equal(p, b) for p, b in zip(again.actor.parameters(), before))
    _update(again, 2)
    assert not again.actor_frozen and again.learning_rate == pytest.approx(2e-5)
    assert "actor_warmup" not in again.save()
    played = _algorithm(SyncFreePPO, actor, critic, desired_kl=0.01)
    played.load(copy.deepcopy(saved), {"actor": True, "iteration": True}, True)  # play / export: no training state
    assert not played.actor_frozen



@pytest.mark.parametrize("rnd", [False, True])
def test_the_episode_logger_keeps_rsl_rls_episode_figures_reading_once_per_iteration(rnd, monkeypatch):
    """wbpose.rl.EpisodeLogger against rsl_rl's Logger over the same steps: the same finished
    episodes' rewards and lengths in the same order (the last 100 kept), the running sums alike,
    and no host read until the iteration's log."""
    from rsl_rl.utils.logger import Logger

    from wbpose.rl import EpisodeLogger

    cfg = {"algorithm": {"rnd_cfg": {"weight": 1.0} if rnd else None}, "num_steps_per_env": 24}
    kwargs = dict(log_dir=None, cfg=cfg, env_cfg={}, num_envs=ENVS, is_distributed=False, gpu_world_size=1,
                  gpu_global_rank=0, device="cpu")
    ours, theirs = EpisodeLogger(**kwargs), Logger(**kwargs)
    ours.writer = theirs.writer = object()  # logging on (rsl_rl skips the bookkeeping without a writer)
    gen = torch.Generator().manual_seed(3)
    reads = []
    monkeypatch.setattr(torch.Tensor, "cpu", lambda self, _f=torch.Tensor.cpu: reads.append(1) or _f(self))
    for it in range(3):
        ours_reads = 0
        for _ in range(24):
            rewards = torch.randn(ENVS, generator=gen)
            dones = (torch.rand(ENVS, generator=gen) < 0.08).float()
            intrinsic = torch.rand(ENVS, generator=gen) if rnd else None
            before = len(reads)
            ours.process_env_step(rewards, dones, {}, intrinsic)
            ours_reads += len(reads) - before
            before = len(reads)
            theirs.process_env_step(rewards, dones, {}, intrinsic)
            assert len(reads) > before  # rsl_rl moves the finished episodes to the host every step
        assert ours_reads == 0
        ours.flush()
        assert len(theirs.rewbuffer) > 0
        assert list(ours.rewbuffer) == pytest.approx(list(theirs.rewbuffer))
        assert list(ours.lenbuffer) == list(theirs.lenbuffer)
        if rnd:
            assert list(ours.erewbuffer) == pytest.approx(list(theirs.erewbuffer))
            assert list(ours.irewbuffer) == pytest.approx(list(theirs.irewbuffer))
        assert torch.allclose(ours.cur_reward_sum, theirs.cur_reward_sum)
        assert torch.equal(ours.cur_episode_length, theirs.cur_episode_length)
    assert len(theirs.rewbuffer) == 100  # the deque's bound reached: the kept episodes are the latest


def test_the_finite_check_reads_once_per_iteration_and_names_the_culprit(monkeypatch):
    """wbpose.rl.FiniteCheck in place of rsl_rl's per-step check_nan: no host read while the
    rollout steps, one at the update, and a ValueError naming the group (or the rewards) that
    held a NaN or Inf value at any step of the rollout."""
    from wbpose.rl import FiniteCheck

    check = FiniteCheck()
    reads = []
    monkeypatch.setattr(torch.Tensor, "cpu", lambda self, _f=torch.Tensor.cpu: reads.append(1) or _f(self))
    monkeypatch.setattr(torch.Tensor, "item", lambda self, _f=torch.Tensor.item: reads.append(1) or _f(self))
    obs = TensorDict({"policy": torch.randn(ENVS, OBS), "critic": torch.randn(ENVS, OBS)}, batch_size=[ENVS])
    rewards, dones = torch.randn(ENVS), torch.zeros(ENVS)
    for _ in range(5):
        check.step(obs, rewards, dones)
    assert reads == []
    check.raise_if_not_finite()  # all finite
    assert len(reads) == 1
    bad = obs.clone()
    bad["critic"][3, 2] = float("nan")
    check.step(obs, rewards, dones)
    check.step(bad, rewards, dones)  # one step of the rollout is enough
    check.step(obs, rewards, dones)
    with pytest.raises(ValueError, match="observation group 'critic'"):
        check.raise_if_not_finite()
    check.step(obs, torch.full((ENVS,), float("inf")), dones)
    with pytest.raises(ValueError, match="the rewards"):
        check.raise_if_not_finite()
    check.raise_if_not_finite()  # nothing pending: no read, no error


class _NanEnv:
    """A VecEnv of random observations whose rewards turn NaN at step ``nan_at``."""

    def __init__(self, nan_at: int):
        self.num_envs, self.num_actions, self.max_episode_length, self.device = ENVS, ACT, 50, "cpu"
        self.episode_length_buf = torch.zeros(ENVS, dtype=torch.long)
        self.cfg, self.steps, self.nan_at = {}, 0, nan_at

    def get_observations(self):
        return TensorDict({"policy": torch.randn(ENVS, OBS), "critic": torch.randn(ENVS, OBS)}, batch_size=[ENVS])

    def step(self, actions):
        self.steps += 1
        rewards = torch.full((ENVS,), float("nan")) if self.steps == self.nan_at else torch.randn(ENVS)
        return self.get_observations(), rewards, torch.zeros(ENVS, dtype=torch.long), {"time_outs": torch.zeros(ENVS)}


@pytest.mark.parametrize("nan_at", [None, 30])
def test_the_runner_stops_before_learning_from_a_rollout_with_nan(nan_at):
    """With check_for_nan (the default), a NaN reward anywhere in a rollout ends training with
    rsl_rl's kind of error before that rollout's update; a finite run trains on."""
    from wbpose.agents import AgentCfg
    from wbpose.rl import Runner

    agent = AgentCfg(num_steps_per_env=STEPS, max_iterations=6)
    agent.obs_groups = {"actor": ["policy"], "critic": ["critic"]}
    agent.algorithm.class_name = "PPO"
    runner = Runner(_NanEnv(nan_at or 10**9), agent.to_rsl_rl(), log_dir=None, device="cpu")
    updates = []
    update = runner.alg.update
    runner.alg.update = lambda: updates.append(1) or update()
    if nan_at is None:
        runner.learn(6)
        assert len(updates) == 6
    else:
        with pytest.raises(ValueError, match="rewards .* NaN or Inf"):
            runner.learn(6)
        assert len(updates) == (nan_at - 1) // STEPS  # the rollouts before the one with the NaN
    assert runner.cfg["check_for_nan"] is True  # restored after learning


def test_the_task_actors_draw_their_actions_as_rsl_rls_gaussian_would():
    """The agent config's actors use wbpose.ppo.GaussianDistribution (mean + std * N(0, 1), no
    host read): the same distribution as rsl_rl's draw by torch.normal, the same parameters."""
    from rsl_rl.modules.distribution import GaussianDistribution as RslRlGaussian

    from wbpose import tasks
    from wbpose.ppo import GaussianDistribution

    cfg = tasks.get("pose_tracking").agent_cfg().to_rsl_rl()
    assert cfg["actor"]["distribution_cfg"]["class_name"] == "wbpose.ppo:GaussianDistribution"
    ours, theirs = GaussianDistribution(3, init_std=0.4), RslRlGaussian(3, init_std=0.4)
    assert ours.state_dict().keys() == theirs.state_dict().keys()  # checkpoints load either way
    mean = torch.tensor([[0.5, -1.0, 2.0]]).expand(200_000, 3)
    torch.manual_seed(1)
    ours.update(mean)
    theirs.update(mean)
    a, b = ours.sample(), theirs.sample()
    assert a.shape == b.shape == (200_000, 3)
    for x in (a, b):
        assert torch.allclose(x.mean(0), mean[0], atol=0.005)
        assert torch.allclose(x.std(0), torch.full((3,), 0.4), atol=0.005)
    assert torch.allclose(ours.log_prob(a), theirs.log_prob(a))
