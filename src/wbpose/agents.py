"""Agent configs: rsl_rl's OnPolicyRunner settings as a dataclass, turned into its dict.

Defaults are legged_gym's PPO hyper-parameters with the paper's networks (actor and critic
MLPs [512, 256, 128], ELU) and observation normalisation; 24 steps per env per iteration.
"""

from __future__ import annotations

import dataclasses

from wbpose.config import NON_NEGATIVE, at_least, bounded, check_bounds, in_range, positive, to_dict
from wbpose.errors import ConfigError, closest


@dataclasses.dataclass
class PPOCfg:
    class_name: str = "wbpose.ppo:SyncFreePPO"
    """rsl_rl's PPO with an update that does not wait for the GPU per mini-batch (wbpose.ppo);
    "PPO" selects rsl_rl's own class."""
    value_loss_coef: float = bounded(1.0, NON_NEGATIVE)
    use_clipped_value_loss: bool = True
    clip_param: float = positive(0.2)
    entropy_coef: float = bounded(0.01, NON_NEGATIVE)
    num_learning_epochs: int = at_least(1, 5)
    num_mini_batches: int = at_least(1, 4)
    learning_rate: float = positive(1e-3)
    critic_learning_rate: float | None = positive(None)
    """SyncFreePPO: the critic's own fixed learning rate (None: the actor's, as in rsl_rl, one rate
    for both). The adaptive schedule reads the actor's KL alone; where that KL stays high it holds
    a shared rate at its 1e-5 floor, and the critic with it (wbpose.ppo)."""
    schedule: str = "adaptive"
    gamma: float = in_range(0, 1, 0.99)
    lam: float = in_range(0, 1, 0.95)
    desired_kl: float = positive(0.01)
    max_grad_norm: float = positive(1.0)
    cuda_graph: bool = True
    """SyncFreePPO: replay each mini-batch update as one CUDA graph where it can (CUDA, one
    GPU; elsewhere, and with rsl_rl's own PPO, the eager update runs). H100, 4096 envs: learning
    0.18 -> 0.05 s per iteration (docs/benchmarks.md)."""


@dataclasses.dataclass
class ModelCfg:
    class_name: str = "MLPModel"
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    obs_normalization: bool = True
    init_std: float | None = positive(None)
    """Initial action std (actor only; None: a deterministic critic head)."""
    min_std: float | None = positive(None)
    """A floor under the learned action std (actor only): the Gaussian's ``std_range`` starts
    there, so the std the rollouts draw with and the export reports is never below it (None:
    rsl_rl's 1e-6). Below the floor the std parameter gets no gradient."""


@dataclasses.dataclass
class ScheduleCfg:
    """The exploration schedule of a long run, by iteration, so that one command (resumed chunk
    by chunk or not) trains the whole recipe: until ``start`` the actor's std is learned under
    ``agent.algorithm.entropy_coef``; from ``start`` on the entropy bonus is ``entropy_coef`` and
    every ``every`` iterations (at ``start``, ``start + every``, ...) each action's std is set
    back to ``action_std``, then falls as the policy learns. A policy trained with the bonus
    settles at a std of 0.2-0.25 with its mean tuned for that noise; without the bonus the std
    falls to a few hundredths within about a thousand iterations and the learning rate sits on
    the adaptive rule's floor, where further iterations stop gaining; setting it back makes the
    policy explore again (docs/training.md, measured changes)."""
    start: int | None = at_least(0, None)
    """The first iteration of the schedule (None: off, the std is learned throughout)."""
    every: int = at_least(1, 1200)
    action_std: float = positive(0.15)
    entropy_coef: float = bounded(0.0, NON_NEGATIVE)

    def at(self, iteration: int) -> tuple[float | None, float | None]:
        """(entropy_coef, action_std to set) before ``iteration``'s rollout; None: unchanged."""
        if self.start is None or iteration < self.start:
            return None, None
        restart = (iteration - self.start) % self.every == 0
        return float(self.entropy_coef), (float(self.action_std) if restart else None)


@dataclasses.dataclass
class AgentCfg:
    experiment_name: str = "default"
    num_steps_per_env: int = at_least(1, 24)
    max_iterations: int = at_least(1, 1500)
    """The run's total; a resumed run trains until it."""
    save_interval: int = at_least(1, 50)
    """Iterations between two checkpoints (rsl_rl saves when the iteration is a multiple of it)."""
    seed: int = 42
    init_at_random_ep_len: bool = True
    obs_groups: dict[str, list[str]] = dataclasses.field(
        default_factory=lambda: {"actor": ["policy"], "critic": ["critic"]})
    algorithm: PPOCfg = dataclasses.field(default_factory=PPOCfg)
    actor: ModelCfg = dataclasses.field(default_factory=lambda: ModelCfg(init_std=1.0))
    critic: ModelCfg = dataclasses.field(default_factory=ModelCfg)
    logger: str = "tensorboard"
    """Where rsl_rl writes the training curves: "tensorboard" (event files in the run folder) or
    "wandb" (the same files, and a Weights & Biases run named as the run folder, in
    ``wandb_project``; needs the wandb package, the ``wandb`` extra)."""
    wandb_project: str = "wbpose"
    check_for_nan: bool = True
    schedule: ScheduleCfg = dataclasses.field(default_factory=ScheduleCfg)

    def to_rsl_rl(self) -> dict:
        check_bounds(self, "agent")  # a config made in code skips the command line's check
        floor = self.actor.min_std
        if self.schedule.start is not None and floor is not None and self.schedule.action_std < floor:
            raise ConfigError(f"agent.schedule.action_std={self.schedule.action_std} is below agent.actor.min_std={floor}")
        cfg = to_dict(self)
        cfg.pop("schedule")  # applied by wbpose.rl.Runner, not rsl_rl's
        cfg["logger"] = _log_writer(self.logger, self.wandb_project)
        algorithm = cfg["algorithm"]
        graph = algorithm.pop("cuda_graph")
        critic_lr = algorithm.pop("critic_learning_rate")
        if _is_sync_free(algorithm["class_name"]):  # rsl_rl's own PPO takes no such arguments
            algorithm["cuda_graph"] = graph
            if critic_lr is not None:
                algorithm["critic_learning_rate"] = float(critic_lr)
        elif critic_lr is not None:
            raise ConfigError(f"agent.algorithm.critic_learning_rate needs agent.algorithm.class_name="
                              f"wbpose.ppo:SyncFreePPO (this run: {algorithm['class_name']}; rsl_rl's PPO has one "
                              "rate for actor and critic)")
        for key in ("actor", "critic"):
            model = cfg[key]
            _check_activation(f"agent.{key}.activation", model["activation"])
            std, floor = model.pop("init_std"), model.pop("min_std")
            model["hidden_dims"] = list(model["hidden_dims"])
            if floor is not None and std is None:
                raise ConfigError(f"agent.{key}.min_std={floor}: agent.{key} has no action std (init_std is null)")
            if std is not None:
                model["distribution_cfg"] = {"class_name": "wbpose.ppo:GaussianDistribution", "init_std": std}
                if floor is not None:
                    model["distribution_cfg"]["std_range"] = [float(floor), 1e6]
        return cfg

    def require_logger(self) -> None:
        """ConfigError unless the package ``logger`` writes through is installed: what train.py
        checks before it builds the env (play.py reads a run's agent config without logging)."""
        if self.logger == "wandb":
            from wbpose.extras import require

            require("wandb", "agent.logger=wandb")


LOGGERS = ("tensorboard", "wandb")


def _log_writer(logger: str, wandb_project: str) -> str | dict:
    """rsl_rl's ``logger`` entry: "tensorboard", or the dict form that rsl_rl 5.5 takes for its
    other writers (its plain "wandb" still works but warns that it is deprecated)."""
    if logger not in LOGGERS:
        raise ConfigError(f"agent.logger={logger!r}: choose from {', '.join(LOGGERS)}{closest(str(logger), LOGGERS)}")
    if logger == "tensorboard":
        return "tensorboard"
    if not wandb_project:
        raise ConfigError("agent.logger=wandb needs agent.wandb_project (the W&B project to log to)")
    return {"class_name": "rsl_rl.utils.wandb_log_writer:WandbLogWriter", "project_name": wandb_project}


def _check_activation(key: str, name: str) -> None:
    from rsl_rl.utils import resolve_nn_activation

    try:
        resolve_nn_activation(name)
    except ValueError as exc:
        raise ConfigError(f"{key}={name}: {exc}") from None


def _is_sync_free(class_name: str) -> bool:
    """Whether the algorithm class (rsl_rl's naming: "PPO", "module:Class") is SyncFreePPO or
    a subclass, which alone take ``cuda_graph``."""
    from rsl_rl.utils import resolve_callable

    from wbpose.ppo import SyncFreePPO

    try:
        cls = resolve_callable(class_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ConfigError(f"agent.algorithm.class_name={class_name}: {exc}") from None
    return isinstance(cls, type) and issubclass(cls, SyncFreePPO)
