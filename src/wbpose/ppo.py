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
  mini-batch.

Checkpoints keep rsl_rl's format (a float learning rate, an unfused Adam), so either class
loads the other's. Recurrent models, RND, symmetry and optimisers other than Adam take rsl_rl's
own update. Select it with ``agent.algorithm.class_name=wbpose.ppo:SyncFreePPO`` (the tasks'
default) or go back with ``agent.algorithm.class_name=PPO``.
"""

from __future__ import annotations

from itertools import chain

import torch
from rsl_rl.algorithms import PPO


class SyncFreePPO(PPO):
    def __init__(self, *args, optimizer: str = "adam", **kwargs) -> None:
        super().__init__(*args, optimizer=optimizer, **kwargs)
        self._fast = (optimizer == "adam" and self.rnd is None and self.symmetry is None
                      and not (self.actor.is_recurrent or self.critic.is_recurrent))
        self._lr = None
        if self._fast:
            params = chain(self.actor.parameters(), self.critic.parameters())
            self._lr = torch.tensor(float(self.learning_rate), device=self.device)
            self.optimizer = torch.optim.Adam(params, lr=self._lr, fused=True)

    # -- the learning rate on the device -------------------------------------------------------

    def _adopt_device_lr(self) -> None:
        """After a load: the groups read the device learning rate again, Adam runs fused."""
        self._lr = torch.tensor(float(self.learning_rate), device=self.device)
        for group in self.optimizer.param_groups:
            group.update(lr=self._lr, fused=True, foreach=None, capturable=False)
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
        lr.copy_(new)

    # -- update -------------------------------------------------------------------------------

    def update(self) -> dict[str, float]:
        if not self._fast:
            return super().update()
        adaptive = self.desired_kl is not None and self.schedule == "adaptive"
        sums = torch.zeros(3, device=self.device)  # value, surrogate, entropy
        updates = 0
        for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
            with torch.amp.autocast(device_type=torch.device(self.device).type,
                                    enabled=self.use_mixed_precision, dtype=torch.bfloat16):
                self.actor(batch.observations, stochastic_output=True)
                log_prob = self.actor.get_output_log_prob(batch.actions)
                values = self.critic(batch.observations)
                entropy = self.actor.output_entropy.mean()
                if adaptive:
                    with torch.no_grad():
                        kl = self.actor.get_kl_divergence(batch.old_distribution_params,
                                                          self.actor.output_distribution_params).mean()
                        if self.is_multi_gpu:  # every rank then takes the same decision
                            torch.distributed.all_reduce(kl, op=torch.distributed.ReduceOp.SUM)
                            kl = kl / self.gpu_world_size
                        self._adapt_lr(kl)
                advantages = batch.advantages.squeeze()
                ratio = torch.exp(log_prob - batch.old_actions_log_prob.squeeze())
                clipped = torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)
                surrogate = torch.max(-advantages * ratio, -advantages * clipped).mean()
                if self.use_clipped_value_loss:
                    clipped_values = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                    value_loss = torch.max((values - batch.returns).pow(2),
                                           (clipped_values - batch.returns).pow(2)).mean()
                else:
                    value_loss = (batch.returns - values).pow(2).mean()
                loss = surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy
            self.optimizer.zero_grad()
            loss.backward()
            if self.is_multi_gpu:
                self.reduce_parameters()
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            sums += torch.stack((value_loss.detach(), surrogate.detach(), entropy.detach()))
            updates += 1

        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        self.storage.clear()
        *means, lr = torch.cat((sums / max(updates, 1), self._lr.view(1))).tolist()  # the one read
        self.learning_rate = lr
        return {"value": means[0], "surrogate": means[1], "entropy": means[2]}

    # -- checkpoints in rsl_rl's format ---------------------------------------------------------

    def save(self) -> dict:
        saved = super().save()
        if self._fast:
            for group in saved["optimizer_state_dict"]["param_groups"]:
                group.update(lr=float(self._lr), fused=None)
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        resumed = super().load(loaded_dict, load_cfg, strict)
        if self._fast:
            self._adopt_device_lr()
        return resumed
