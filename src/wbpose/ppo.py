"""PPO whose update never waits for the GPU inside its epoch loop.

rsl_rl's ``PPO.update`` reads the GPU five times per mini-batch: two comparisons of the KL
divergence with its bounds (Python branches on a CUDA value) and three ``.item()`` calls for the
logged losses. Each read stops the host until the GPU has finished everything queued, so the
host's kernel launches (forward, backward, optimiser) and the GPU's work add up instead of
overlapping. ``SyncFreePPO`` computes the same losses, the same clipping and the same
KL-adaptive learning rate, but:

- the learning rate is a 0-d tensor on the device, raised or lowered there with
  ``torch.where`` from each mini-batch's KL, and read by a fused Adam (one kernel for all
  parameters instead of a few per parameter);
- the losses are summed on the device and read once, with the learning rate, after the last
  mini-batch. So is the KL between the rollout's policy and each mini-batch's, which the
  adaptive rule reads: ``update()`` returns its mean as ``kl`` (logged as ``Loss/kl``, and in
  the console as "Mean kl loss"), which rsl_rl does not log.

With ``cuda_graph=True`` (``agent.algorithm.cuda_graph=true``; CUDA and one GPU only) each
mini-batch update is also replayed as one captured CUDA graph, its inputs gathered into fixed
buffers (docs/benchmarks.md says what has been measured of it).

``critic_learning_rate=<lr>`` gives the critic its own fixed learning rate (a second parameter
group of the same Adam) while the actor's follows the KL rule; rsl_rl has one rate for both.
The KL rule reads the actor alone: at the small action stds of fine-tuning (0.02-0.1) the KL
per update stays above its 0.01 target and the rule holds a shared rate at its 1e-5 floor,
where the critic would learn at a hundredth of the configured 1e-3 (docs/training.md).
Checkpoints still hold one group (at the actor's rate), so rsl_rl's PPO loads them.

``freeze_actor(n)`` makes the next ``n`` updates train the critic alone (the actor's loss
scaled by a device-side 0, the learning rate held): a critic warm-up for a run whose actor
starts from a trained policy (``train.py init_policy=``), so that the first policy updates see
values of this policy, not of a fresh critic.

Checkpoints keep rsl_rl's format (a float learning rate, an unfused Adam), so either class
loads the other's. Recurrent models, RND, symmetry and optimisers other than Adam take rsl_rl's
own update. Select it with ``agent.algorithm.class_name=wbpose.ppo:SyncFreePPO`` (the tasks'
default) or go back with ``agent.algorithm.class_name=PPO``.
"""

from __future__ import annotations

import warnings
from itertools import chain

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules.distribution import GaussianDistribution as _RslRlGaussian
from tensordict import TensorDict


class GaussianDistribution(_RslRlGaussian):
    """rsl_rl's Gaussian action distribution, sampled as mean + std * N(0, 1). torch.normal with a
    tensor std checks on the host that no std is negative, a read of the GPU at every action
    drawn in the rollout; the std here is clamped into ``std_range`` (positive) already."""

    def sample(self) -> torch.Tensor:
        d = self._distribution
        return torch.addcmul(d.loc, d.scale, torch.randn_like(d.loc))


class SyncFreePPO(PPO):
    def __init__(self, *args, optimizer: str = "adam", cuda_graph: bool = False,
                 critic_learning_rate: float | None = None, **kwargs) -> None:
        super().__init__(*args, optimizer=optimizer, **kwargs)
        self._fast = (optimizer == "adam" and self.rnd is None and self.symmetry is None
                      and not (self.actor.is_recurrent or self.critic.is_recurrent))
        self.cuda_graph = bool(cuda_graph and self._fast and not self.is_multi_gpu
                               and torch.device(self.device).type == "cuda")
        """Replay each mini-batch update (forward, backward, clipping, Adam, learning-rate rule)
        as one captured CUDA graph: CUDA only, one GPU; elsewhere the eager update runs."""
        self._lr = None
        self._graph = None
        self._sums = torch.zeros(4, device=self.device)  # value, surrogate, entropy losses and the KL summed
        self._actor_gain = torch.ones((), device=self.device)  # 0 while the actor is frozen
        self._frozen_updates, self._restart_lr = 0, 1e-5
        self._critic_lr = None
        """The critic's own learning rate (a 0-d device tensor), or None: the actor's."""
        if critic_learning_rate is not None:
            if not self._fast:
                raise ValueError("critic_learning_rate needs SyncFreePPO's own update (Adam, no RND, symmetry "
                                 "or recurrence)")
            if not critic_learning_rate > 0:
                raise ValueError(f"critic_learning_rate must be > 0, got {critic_learning_rate}")
            self._critic_lr = torch.tensor(float(critic_learning_rate), device=self.device)
        if self._fast:
            self._lr = torch.tensor(float(self.learning_rate), device=self.device)
            self.optimizer = torch.optim.Adam(self._param_groups(), lr=self._lr, fused=True,
                                              capturable=self.cuda_graph)

    def _param_groups(self) -> list[dict]:
        """rsl_rl's parameters, actor first: one group, or with a critic rate two (the same order,
        so the optimiser's per-parameter state is numbered as in one group)."""
        params = list(dict.fromkeys(chain(self.actor.parameters(), self.critic.parameters())))
        if self._critic_lr is None:
            return [{"params": params}]
        n = self._actor_param_count()
        return [{"params": params[:n]}, {"params": params[n:], "lr": self._critic_lr}]

    def _actor_param_count(self) -> int:
        return len(list(dict.fromkeys(self.actor.parameters())))

    @property
    def critic_learning_rate(self) -> float | None:
        return None if self._critic_lr is None else float(self._critic_lr)

    # -- critic warm-up ------------------------------------------------------------------------

    def freeze_actor(self, updates: int, restart_lr: float = 1e-5, critic_lr: float | None = None) -> None:
        """Train the critic alone for the next ``updates`` updates: the actor's parameters (its
        std too) and the learning rate stay as they are; its observation normaliser still
        follows the data. Afterwards the actor's Adam moments start from zero at step 0, as a
        fresh optimiser's would (their step count kept running while frozen, which would scale
        its first steps up), and, with the adaptive schedule, the learning rate restarts at
        ``restart_lr``: a fresh Adam's first steps move every weight by about the learning rate,
        which at the critic's 1e-3 wrecks a trained actor before the KL rule can lower it (a
        first update's surrogate of +0.29 against -0.03 afterwards, CPU, 128 worlds); from the
        floor the rule raises it as far as the KL allows, 1.5x per mini-batch. ``updates=0``:
        no warm-up, the restart alone, at once. ``critic_lr``: the learning rate of the warm-up
        (default: the current one), e.g. a resumed run's critic learning a changed reward at the
        configured 1e-3 where its actor's schedule had come down to the floor."""
        if updates < 0:
            raise ValueError(f"freeze_actor: updates must be >= 0, got {updates}")
        if updates and not self._fast:
            raise ValueError("freeze_actor needs SyncFreePPO's own update (Adam, no RND, symmetry or recurrence)")
        if critic_lr is not None and not critic_lr > 0:
            raise ValueError(f"freeze_actor: critic_lr must be > 0, got {critic_lr}")
        if critic_lr is not None and self._critic_lr is not None:
            raise ValueError(f"the critic learns at its own critic_learning_rate ({float(self._critic_lr):g}); "
                             "a warm-up takes no other critic_lr")
        self._frozen_updates, self._restart_lr = int(updates), float(restart_lr)
        self._actor_gain.fill_(0.0 if updates else 1.0)
        if updates:  # zero gradients move nothing only from zero moments
            self._reset_actor_moments()
            if critic_lr is not None:
                self._lr.fill_(float(critic_lr))
                self.learning_rate = float(critic_lr)
        else:
            self._restart_adaptive_lr()

    def set_entropy_coef(self, value: float) -> None:
        """A new entropy bonus; a captured update holds the old one as a constant, so capture again."""
        self.entropy_coef = float(value)
        self._graph = None

    @property
    def actor_frozen(self) -> bool:
        return self._frozen_updates > 0

    def _end_of_update(self) -> None:
        if not self._frozen_updates:
            return
        self._frozen_updates -= 1
        if self._frozen_updates:
            return
        self._actor_gain.fill_(1.0)
        self._reset_actor_moments()
        self._restart_adaptive_lr()

    def _restart_adaptive_lr(self) -> None:
        if self._fast and self.desired_kl is not None and self.schedule == "adaptive":
            self._lr.fill_(self._restart_lr)
            self.learning_rate = self._restart_lr

    def _reset_actor_moments(self) -> None:
        for p in self.actor.parameters():  # in place: a captured graph holds these tensors
            for value in self.optimizer.state.get(p, {}).values():
                if isinstance(value, torch.Tensor):
                    value.zero_()

    # -- the learning rate on the device -------------------------------------------------------

    def _adopt_device_lr(self) -> None:
        """After a load: the groups read the device learning rate again, Adam runs fused."""
        self._lr = torch.tensor(float(self.learning_rate), device=self.device)
        self._graph = None  # new optimiser state tensors: capture again
        for i, group in enumerate(self.optimizer.param_groups):
            lr = self._critic_lr if i == 1 else self._lr
            group.update(lr=lr, fused=True, foreach=None, capturable=self.cuda_graph)
        for state in self.optimizer.state.values():
            if "step" in state:  # fused Adam keeps its step count on the parameters' device
                state["step"] = state["step"].to(device=self.device, dtype=torch.float32)

    def _adapt_lr(self, kl_mean: torch.Tensor) -> None:
        """rsl_rl's adaptive schedule, on the device: /1.5 above 2 x desired_kl (not below 1e-5),
        x1.5 below desired_kl / 2 for a positive KL (not above 1e-2)."""
        lr, target = self._lr, self.desired_kl
        lowered = torch.clamp(lr / 1.5, min=1e-5)
        raised = torch.clamp(lr * 1.5, max=1e-2)
        new = torch.where(kl_mean > 2.0 * target, lowered,
                          torch.where((kl_mean < target / 2.0) & (kl_mean > 0.0), raised, lr))
        lr.copy_(torch.where(self._actor_gain > 0.0, new, lr))  # held while the actor is frozen

    # -- update -------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        if not self._fast:
            return super().update()
        self._sums.zero_()
        if self.cuda_graph:
            self._graph_update()
        else:
            for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
                self._minibatch(batch.observations, batch.actions, batch.values, batch.advantages,
                                batch.returns, batch.old_actions_log_prob, batch.old_distribution_params)
        obs = self.storage.observations.flatten(0, 1)
        for model in (self.actor, self.critic):
            _update_normalization_in_place(model, obs)
        self.storage.clear()
        self._end_of_update()
        updates = self.num_learning_epochs * self.num_mini_batches
        *means, lr = torch.cat((self._sums / updates, self._lr.view(1))).tolist()  # the one read
        self.learning_rate = lr
        return {"value": means[0], "surrogate": means[1], "entropy": means[2], "kl": means[3]}

    def _minibatch(self, obs, actions, old_values, advantages, returns, old_log_prob, old_params,
                   capturing: bool = False) -> None:
        """One mini-batch: rsl_rl's losses, the learning-rate rule, one clipped Adam step."""
        if self.normalize_advantage_per_mini_batch:
            with torch.no_grad():
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        with torch.amp.autocast(device_type=torch.device(self.device).type,
                                enabled=self.use_mixed_precision, dtype=torch.bfloat16):
            # the action distribution at obs, without rsl_rl's forward's draw from it: the update
            # never uses the draw, and a CUDA graph capture refuses it
            self.actor.distribution.update(self.actor.mlp(self.actor.get_latent(obs)))
            log_prob = self.actor.get_output_log_prob(actions)
            values = self.critic(obs)
            entropy = self.actor.output_entropy.mean()
            with torch.no_grad():  # logged always (Loss/kl), the schedule's input where adaptive
                kl = self.actor.get_kl_divergence(old_params, self.actor.output_distribution_params).mean()
                if self.desired_kl is not None and self.schedule == "adaptive":
                    if self.is_multi_gpu:  # every rank then takes the same decision
                        torch.distributed.all_reduce(kl, op=torch.distributed.ReduceOp.SUM)
                        kl = kl / self.gpu_world_size
                    self._adapt_lr(kl)
            advantages = advantages.squeeze()
            ratio = torch.exp(log_prob - old_log_prob.squeeze())
            clipped = torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)
            surrogate = torch.max(-advantages * ratio, -advantages * clipped).mean()
            if self.use_clipped_value_loss:
                clipped_values = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
                value_loss = torch.max((values - returns).pow(2), (clipped_values - returns).pow(2)).mean()
            else:
                value_loss = (returns - values).pow(2).mean()
            loss = self._actor_gain * (surrogate - self.entropy_coef * entropy) + self.value_loss_coef * value_loss
        if not capturing:  # a captured backward writes the gradients the capture allocated
            self.optimizer.zero_grad()
        loss.backward()
        if self.is_multi_gpu:
            self.reduce_parameters()
        torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        self._sums += torch.stack((value_loss.detach(), surrogate.detach(), entropy.detach(), kl.float()))

    # -- the captured update ------------------------------------------------------------------

    _WARMUP = 3
    """Eager mini-batches (on a side stream) before the capture, as CUDA graphs of autograd need."""

    def _graph_update(self) -> None:
        """The same mini-batches as rsl_rl's generator (one permutation, reused by every epoch),
        gathered into fixed buffers that one captured graph reads."""
        st = self.storage
        size = st.num_envs * st.num_transitions_per_env // self.num_mini_batches
        perm = torch.randperm(self.num_mini_batches * size, device=self.device)
        sources = {f"obs/{k}": v.flatten(0, 1) for k, v in st.observations.items()}
        sources.update(actions=st.actions.flatten(0, 1), values=st.values.flatten(0, 1),
                       advantages=st.advantages.flatten(0, 1), returns=st.returns.flatten(0, 1),
                       old_log_prob=st.actions_log_prob.flatten(0, 1))
        sources.update({f"old_param/{i}": p.flatten(0, 1) for i, p in enumerate(st.distribution_params)})
        if self._graph is None or self._static_size != size:
            self._graph, self._static_size, self._warm = None, size, 0
            self._static = {k: torch.empty((size, *v.shape[1:]), dtype=v.dtype, device=v.device)
                            for k, v in sources.items()}
        for _ in range(self.num_learning_epochs):
            for i in range(self.num_mini_batches):
                idx = perm[i * size:(i + 1) * size]
                for key, src in sources.items():
                    torch.index_select(src, 0, idx, out=self._static[key])
                if self._graph is not None:
                    self._graph.replay()
                elif self._warm < self._WARMUP:
                    side = torch.cuda.Stream()
                    side.wait_stream(torch.cuda.current_stream())
                    with torch.cuda.stream(side), warnings.catch_warnings():
                        warnings.simplefilter("ignore", UserWarning)  # capturable Adam run eagerly
                        self._static_minibatch()
                    torch.cuda.current_stream().wait_stream(side)
                    self._warm += 1
                else:  # the capture runs nothing; the replay then does this mini-batch
                    self.optimizer.zero_grad(set_to_none=True)
                    graph = torch.cuda.CUDAGraph()
                    with torch.cuda.graph(graph):
                        self._static_minibatch(capturing=True)
                    self._graph = graph
                    graph.replay()

    def _static_minibatch(self, capturing: bool = False) -> None:
        s = self._static
        obs = TensorDict({k.removeprefix("obs/"): v for k, v in s.items() if k.startswith("obs/")},
                         batch_size=[self._static_size])
        params = tuple(v for k, v in s.items() if k.startswith("old_param/"))
        self._minibatch(obs, s["actions"], s["values"], s["advantages"], s["returns"], s["old_log_prob"], params,
                        capturing)

    # -- checkpoints in rsl_rl's format ---------------------------------------------------------

    def save(self) -> dict:
        saved = super().save()
        if self._fast:
            state = saved["optimizer_state_dict"]
            groups = state["param_groups"]
            if len(groups) == 2:  # rsl_rl's one group: the critic's rate is the config's, not the file's
                state["param_groups"] = [{**groups[0], "params": groups[0]["params"] + groups[1]["params"]}]
            for group in state["param_groups"]:
                group.update(lr=float(self._lr), fused=None, capturable=False)
        if self._frozen_updates:  # a checkpoint inside the critic warm-up resumes inside it
            saved["actor_warmup"] = {"updates": self._frozen_updates, "restart_lr": self._restart_lr}
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        self._graph = None  # the optimiser's state tensors are replaced: capture again
        if self._critic_lr is not None and (load_cfg is None or load_cfg.get("optimizer")):
            loaded_dict = {**loaded_dict, "optimizer_state_dict": self._split_groups(loaded_dict["optimizer_state_dict"])}
        resumed = super().load(loaded_dict, load_cfg, strict)
        if self._fast:
            self._adopt_device_lr()
        warmup = loaded_dict.get("actor_warmup")
        if warmup and (load_cfg is None or load_cfg.get("optimizer", False)):  # training resumes
            self.freeze_actor(int(warmup["updates"]), float(warmup["restart_lr"]))
        return resumed

    def _split_groups(self, state: dict) -> dict:
        """A checkpoint's one group (rsl_rl's format) as this optimiser's two: actor, critic."""
        groups = state["param_groups"]
        if len(groups) != 1:
            return state
        n = self._actor_param_count()
        ids = groups[0]["params"]
        return {**state, "param_groups": [{**groups[0], "params": ids[:n]},
                                          {**groups[0], "params": ids[n:], "lr": float(self._critic_lr)}]}


def _update_normalization_in_place(model, obs) -> None:
    """rsl_rl's normaliser update rebinds its std buffer to a new tensor; copy it back into the
    old one, whose address a captured graph holds."""
    norm = getattr(model, "obs_normalizer", None)
    kept = getattr(norm, "_std", None)
    model.update_normalization(obs)
    if kept is not None and norm._std is not kept:
        kept.copy_(norm._std)
        norm._std = kept
