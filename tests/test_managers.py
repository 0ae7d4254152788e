"""The managers' behaviour, mostly on a small fake env (no physics), plus a few checks of the
real pose-tracking environment on the CPU (one env for the whole module)."""

import re
from types import SimpleNamespace

import pytest
import torch

from wbpose.managers import (
    ActionManager,
    CommandManager,
    CommandTermCfg,
    CurriculumManager,
    CurriculumTermCfg,
    EventManager,
    EventTermCfg,
    JointPositionActionCfg,
    ObservationGroupCfg,
    ObservationManager,
    ObservationTermCfg,
    RewardManager,
    RewardTermCfg,
    RewardWeightRamp,
    TerminationManager,
    TerminationTermCfg,
)
from wbpose.managers.base import TermConfigError
from wbpose.robots import get as get_robot

N = 4
DT = 0.02


def fake_env(n=N, **fields):
    env = SimpleNamespace(num_envs=n, device="cpu", step_dt=DT,
                          episode_length_buf=torch.zeros(n, dtype=torch.long))
    for k, v in fields.items():
        setattr(env, k, v)
    return env


def worlds(*ids, n=N):
    m = torch.zeros(n, dtype=torch.bool)
    m[list(ids)] = True
    return m


def read(attr):
    """A term function returning ``env.<attr>``."""
    return lambda env: getattr(env, attr)


def never_called(env, **_):
    raise AssertionError("this term must not be evaluated")


# ---------------------------------------------------------------------------------- rewards
def test_reward_is_the_weighted_sum_of_terms_times_dt():
    env = fake_env(a=torch.tensor([1.0, 2.0, 3.0, 4.0]), b=torch.tensor([0.5, -1.0, 0.0, 2.0]))

    def scaled(env, attr, k):
        return getattr(env, attr) * k

    rm = RewardManager({
        "a": RewardTermCfg(read("a"), weight=2.0),
        "b": RewardTermCfg(scaled, weight=-0.5, params={"attr": "b", "k": 3.0}),
    }, env)
    reward = rm.compute(DT).clone()
    expected = (2.0 * env.a + -0.5 * 3.0 * env.b) * DT
    torch.testing.assert_close(reward, expected)
    torch.testing.assert_close(rm.step_values["a"], 2.0 * env.a * DT)
    torch.testing.assert_close(rm.step_values["b"], -1.5 * env.b * DT)
    # a second compute is this step's reward, not an accumulation of the first
    torch.testing.assert_close(rm.compute(DT), expected)


def test_a_zero_weight_term_is_not_evaluated():
    env = fake_env(a=torch.ones(N))
    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=1.0),
                        "off": RewardTermCfg(never_called, weight=0.0)}, env)
    torch.testing.assert_close(rm.compute(DT), torch.full((N,), DT))
    assert not rm.episode_sums["off"].any()
    assert "Episode_Reward/off" in rm.log()


def test_episode_sums_accumulate_and_masked_reset_clears_only_those_worlds():
    env = fake_env(a=torch.zeros(N))
    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=3.0)}, env)
    values = [torch.tensor([1.0, 2.0, 3.0, 4.0]), torch.tensor([0.0, 1.0, -1.0, 2.0]),
              torch.tensor([2.0, 2.0, 2.0, 2.0])]
    for v in values:
        env.a = v
        rm.compute(DT)
        env.episode_length_buf += 1
    total = 3.0 * DT * sum(values)
    torch.testing.assert_close(rm.episode_sums["a"], total)

    env.episode_length_buf = torch.tensor([3, 3, 3, 2])  # world 3's episode is 2 steps long
    rm.reset(worlds(1, 3))
    torch.testing.assert_close(rm.episode_sums["a"], torch.tensor([total[0], 0.0, total[2], 0.0]))
    last = rm.last_episode["a"]
    assert last[1].item() == pytest.approx(total[1].item() / (3 * DT))
    assert last[3].item() == pytest.approx(total[3].item() / (2 * DT))
    assert last[0] == 0.0 and last[2] == 0.0
    # the log is the mean over worlds 1 and 3 only (0 and 2 have not finished an episode)
    assert rm.log()["Episode_Reward/a"].item() == pytest.approx((last[1] + last[3]).item() / 2)

    # world 1 goes on from zero; world 0 finishes now: the log covers 0, 1, 3
    env.a = torch.ones(N)
    rm.compute(DT)
    torch.testing.assert_close(rm.episode_sums["a"], torch.tensor([total[0], 0.0, total[2], 0.0]) + 3.0 * DT)
    env.episode_length_buf = torch.tensor([4, 1, 4, 1])
    rm.reset(worlds(0))
    w0 = (total[0].item() + 3.0 * DT) / (4 * DT)
    assert rm.last_episode["a"][0].item() == pytest.approx(w0)
    assert rm.last_episode["a"][1].item() == pytest.approx(last[1].item())  # kept from before
    assert rm.log()["Episode_Reward/a"].item() == pytest.approx((w0 + last[1].item() + last[3].item()) / 3)


def test_reward_peaks_hold_the_largest_step_since_the_last_log_and_skip_void_worlds():
    env = fake_env(a=torch.tensor([1.0, -5.0, 0.5, 0.0]), b=torch.zeros(N))
    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=3.0), "b": RewardTermCfg(read("b"), weight=-1.0),
                        "off": RewardTermCfg(never_called, weight=0.0)}, env)
    rm.compute(DT)
    env.a = torch.tensor([0.0, 1.0, 1e6, 4.0])  # world 2 diverges this step: void
    rm.compute(DT, void=worlds(2))
    log = rm.log()
    # world 1's first step (|-5| x 3), not a later smaller one, nor world 2's void step
    assert log["Reward_peak/a"].item() == pytest.approx(3.0 * 5.0 * DT)
    assert log["Reward_peak/b"].item() == 0.0 and "Reward_peak/off" not in log
    assert rm.episode_sums["a"][2].item() == pytest.approx(3.0 * 0.5 * DT)  # the void step added nothing
    env.a = torch.full((N,), 0.1)
    rm.compute(DT)
    assert rm.log()["Reward_peak/a"].item() == pytest.approx(3.0 * 0.1 * DT)  # restarted by the last log


def test_reward_log_is_zero_not_nan_before_any_episode_ends():
    env = fake_env(a=torch.ones(N))
    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=1.0)}, env)
    rm.compute(DT)
    assert rm.log()["Episode_Reward/a"].item() == 0.0


# ------------------------------------------------------------------------------ terminations
def time_out(env):
    return env.episode_length_buf >= env.max_episode_length


def termination_manager(env):
    return TerminationManager({
        "time_out": TerminationTermCfg(time_out, time_out=True),
        "fell": TerminationTermCfg(read("fell")),
        "flag": TerminationTermCfg(read("flag")),
    }, env)


def test_failures_and_time_outs_are_reported_apart():
    env = fake_env(max_episode_length=10, fell=worlds(0, 1), flag=worlds(2))
    env.episode_length_buf = torch.tensor([3, 10, 3, 12])
    tm = termination_manager(env)
    dones = tm.compute()
    assert tm.terminated.tolist() == [True, True, True, False]
    assert tm.time_outs.tolist() == [False, True, False, True]
    assert tm.dones.tolist() == [True, True, True, True]
    assert torch.equal(dones, tm.dones)

    # the flags are this step's, not an accumulation
    env.fell, env.flag = worlds(), worlds()
    env.episode_length_buf = torch.tensor([4, 0, 4, 0])
    assert not tm.compute().any()
    assert not tm.terminated.any() and not tm.time_outs.any()


def test_the_termination_penalty_is_paid_by_failed_worlds_in_the_step_they_fail_not_by_time_outs():
    from wbpose.tasks.pose_tracking.mdp.rewards import terminated

    env = fake_env(max_episode_length=10, fell=worlds(0, 1), flag=worlds())
    env.episode_length_buf = torch.tensor([3, 10, 3, 12])  # world 1 fails as it times out: a failure
    env.termination_manager = termination_manager(env)
    rm = RewardManager({"termination": RewardTermCfg(terminated, weight=-500.0)}, env)
    env.termination_manager.compute()
    assert rm.compute(DT).tolist() == pytest.approx([-500.0 * DT, -500.0 * DT, 0.0, 0.0])
    env.fell = worlds(2)
    env.episode_length_buf = torch.tensor([0, 0, 4, 0])
    env.termination_manager.compute()
    assert rm.compute(DT).tolist() == pytest.approx([0.0, 0.0, -500.0 * DT, 0.0])


def test_termination_log_gives_the_last_cause_of_finished_worlds():
    env = fake_env(max_episode_length=10, fell=worlds(0), flag=worlds())
    env.episode_length_buf = torch.tensor([3, 10, 3, 3])
    tm = termination_manager(env)
    tm.compute()
    tm.reset(worlds(0, 1))
    log = tm.log()
    assert log["Episode_Termination/fell"].item() == pytest.approx(0.5)
    assert log["Episode_Termination/time_out"].item() == pytest.approx(0.5)
    assert log["Episode_Termination/flag"].item() == 0.0

    # world 2 fails later; worlds 0 and 1 keep their causes though they did not reset again
    env.fell = worlds(2)
    env.episode_length_buf = torch.tensor([1, 1, 4, 4])
    tm.compute()
    tm.reset(worlds(2))
    assert tm.last_cause["fell"].tolist() == [True, False, True, False]
    assert tm.last_cause["time_out"].tolist() == [False, True, False, False]
    log = tm.log()
    assert log["Episode_Termination/fell"].item() == pytest.approx(2 / 3)
    assert log["Episode_Termination/time_out"].item() == pytest.approx(1 / 3)


# ------------------------------------------------------------------------------ observations
def obs_env():
    return fake_env(a=torch.arange(2 * N, dtype=torch.float32).view(N, 2),
                    b=torch.linspace(-5.0, 5.0, 3 * N).view(N, 3),
                    c=torch.full((N, 1), 0.25))


def test_groups_concatenate_terms_in_order_and_clip_then_scale():
    env = obs_env()
    om = ObservationManager({
        "g": ObservationGroupCfg({
            "b": ObservationTermCfg(read("b"), clip=(-1.0, 2.0), scale=3.0),
            "skipped": None,
            "a": ObservationTermCfg(read("a")),
        }, enable_noise=False),
        "h": ObservationGroupCfg({"c": ObservationTermCfg(read("c"), scale=-2.0)}),
    }, env)
    out = om.compute()
    assert set(out) == {"g", "h"}
    # clip to [-1, 2] and then scale by 3: values lie in [-3, 6] (scale then clip would give [-1, 2])
    torch.testing.assert_close(out["g"], torch.cat([env.b.clamp(-1.0, 2.0) * 3.0, env.a], dim=-1))
    assert out["g"].min() == -3.0 and out["g"][:, :3].max() == 6.0
    torch.testing.assert_close(out["h"], torch.full((N, 1), -0.5))
    torch.testing.assert_close(om.compute_group("g"), out["g"])


def test_layout_gives_the_slice_of_every_term():
    env = obs_env()
    om = ObservationManager({"g": ObservationGroupCfg({
        "c": ObservationTermCfg(read("c"), frame="base", units="m"),
        "b": ObservationTermCfg(read("b"), noise=0.1, scale=2.0),
        "a": ObservationTermCfg(read("a"), frame="joint", units="rad"),
    })}, env)
    rows = om.layout("g")  # before any compute: the layout computes the dims itself
    assert [r["name"] for r in rows] == ["c", "b", "a"]
    assert [r["slice"] for r in rows] == [[0, 1], [1, 4], [4, 6]]
    assert rows[0]["frame"] == "base" and rows[0]["units"] == "m"
    assert rows[1]["noise"] == 0.1 and rows[1]["scale"] == 2.0
    out = om.compute()["g"]
    om.enable_noise = False
    out = om.compute()["g"]
    for r, value in zip(rows, (env.c, 2.0 * env.b, env.a)):
        lo, hi = r["slice"]
        torch.testing.assert_close(out[:, lo:hi], value)


def noise_manager(env, group_noise=True):
    return ObservationManager({
        "noisy": ObservationGroupCfg({
            "b": ObservationTermCfg(read("b"), noise=0.1),
            "a": ObservationTermCfg(read("a")),  # no noise of its own
        }, enable_noise=group_noise),
    }, env)


def test_noise_is_added_in_training_within_its_half_width():
    env = obs_env()
    om = noise_manager(env)
    first, second = om.compute()["noisy"], om.compute()["noisy"]
    for out in (first, second):
        diff = out[:, :3] - env.b
        assert diff.abs().max() <= 0.1 + 1e-6
        assert (diff != 0).all()
        assert torch.equal(out[:, 3:], env.a)
    assert not torch.equal(first[:, :3], second[:, :3])


def test_no_noise_in_play_mode_or_where_the_group_turns_it_off():
    env = obs_env()
    clean = torch.cat([env.b, env.a], dim=-1)
    play = noise_manager(env)
    play.enable_noise = False
    assert torch.equal(play.compute()["noisy"], clean)
    assert torch.equal(play.compute()["noisy"], clean)
    quiet = noise_manager(env, group_noise=False)
    assert quiet.enable_noise
    assert torch.equal(quiet.compute()["noisy"], clean)


# ----------------------------------------------------------------------------------- actions
@pytest.fixture(scope="module")
def robot():
    return get_robot("alma")


def action_env(robot, n=3):
    return fake_env(n=n, robot=robot, sim=SimpleNamespace(ctrl=torch.full((n, robot.num_joints), -9.0)))


def test_targets_are_scale_times_action_plus_default_written_to_ctrl(robot):
    env = action_env(robot)
    am = ActionManager({"joint_pos": JointPositionActionCfg(scale=0.5)}, env)
    assert am.num_actions == robot.num_joints == 18
    assert am.joint_names == robot.joint_names
    q_def = torch.tensor(robot.default_joint_pos)
    a = torch.linspace(-1.0, 1.0, 3 * 18).view(3, 18)
    am.process(a)
    torch.testing.assert_close(env.sim.ctrl, 0.5 * a + q_def)
    torch.testing.assert_close(am.targets, 0.5 * a + q_def)
    assert env.sim.ctrl.data_ptr() != am.targets.data_ptr()
    torch.testing.assert_close(am.action, a)


def test_actions_are_clipped_and_prev_action_is_the_previous_one(robot):
    env = action_env(robot)
    am = ActionManager({"joint_pos": JointPositionActionCfg(scale=0.5, clip=(-1.0, 1.0))}, env)
    q_def = torch.tensor(robot.default_joint_pos)
    a1 = torch.full((3, 18), 5.0)
    a1[1] = -7.0
    a1[2] = 0.3
    am.process(a1)
    clipped = a1.clamp(-1.0, 1.0)
    torch.testing.assert_close(am.action, clipped)
    torch.testing.assert_close(env.sim.ctrl, 0.5 * clipped + q_def)
    assert not am.prev_action.any()
    a2 = torch.full((3, 18), -0.2)
    am.process(a2)
    torch.testing.assert_close(am.prev_action, clipped)
    torch.testing.assert_close(am.action, a2)
    torch.testing.assert_close(env.sim.ctrl, 0.5 * a2 + q_def)


def test_action_reset_clears_only_masked_worlds_and_restores_default_targets(robot):
    env = action_env(robot)
    am = ActionManager({"joint_pos": JointPositionActionCfg(scale=0.5)}, env)
    q_def = torch.tensor(robot.default_joint_pos)
    a1, a2 = torch.full((3, 18), 0.4), torch.full((3, 18), -0.6)
    am.process(a1)
    am.process(a2)
    am.reset(worlds(1, n=3))
    assert not am.action[1].any() and not am.prev_action[1].any()
    torch.testing.assert_close(am.targets[1], q_def)
    for w in (0, 2):
        torch.testing.assert_close(am.action[w], a2[w])
        torch.testing.assert_close(am.prev_action[w], a1[w])
        torch.testing.assert_close(am.targets[w], 0.5 * a2[w] + q_def)
    # after the reset the next prev_action of world 1 is zero, the others' is a2
    am.process(a1)
    assert not am.prev_action[1].any()
    torch.testing.assert_close(am.prev_action[0], a2[0])


def test_action_terms_split_joints_and_uncovered_joints_hold_default(robot):
    env = action_env(robot, n=2)
    arm = ("SH_ROT", "SH_FLE", "EL_FLE")
    am = ActionManager({"arm": JointPositionActionCfg(joint_names=arm, scale=2.0, use_default_offset=False)}, env)
    assert am.num_actions == 3 and am.joint_names == arm
    am.process(torch.full((2, 3), 0.1))
    q_def = torch.tensor(robot.default_joint_pos)
    ids = [robot.joint_names.index(j) for j in arm]
    expected = q_def.expand(2, -1).clone()
    expected[:, ids] = 0.2  # q* = scale * a, no offset
    torch.testing.assert_close(env.sim.ctrl, expected)

    with pytest.raises(TermConfigError, match="action term 'x': unknown joint 'EL_FLX'; did you mean 'EL_FLE'"):
        ActionManager({"x": JointPositionActionCfg(joint_names=("EL_FLX",))}, env)
    with pytest.raises(TermConfigError, match="twice: EL_FLE$"):
        ActionManager({"x": JointPositionActionCfg(joint_names=arm),
                       "y": JointPositionActionCfg(joint_names=("EL_FLE",))}, env)


# ------------------------------------------------------------------------------------ events
class Recorder:
    """Term function recording the event mask it saw at each call."""

    def __init__(self):
        self.masks = []

    def __call__(self, env):
        self.masks.append(env.event_mask.clone())


def test_startup_and_reset_events_run_in_their_mode_only_with_the_mask():
    env = fake_env(event_mask=None)
    startup, reset, interval = Recorder(), Recorder(), Recorder()
    em = EventManager({
        "s": EventTermCfg(startup, mode="startup"),
        "r": EventTermCfg(reset, mode="reset"),
        "i": EventTermCfg(interval, mode="interval", interval_range_s=(10.0, 10.0)),
    }, env)
    em.apply("startup", worlds(0, 1, 2, 3))
    assert len(startup.masks) == 1 and startup.masks[0].all() and not reset.masks and not interval.masks
    em.apply("reset", worlds(1, 2))
    assert len(reset.masks) == 1 and reset.masks[0].tolist() == [False, True, True, False]
    assert env.event_mask.tolist() == [False, True, True, False]
    assert len(startup.masks) == 1 and not interval.masks


def test_interval_event_fires_per_world_when_its_timer_runs_out():
    env = fake_env(event_mask=None)
    rec = Recorder()
    em = EventManager({"push": EventTermCfg(rec, mode="interval", interval_range_s=(0.1, 0.1))}, env)
    everyone = worlds(0, 1, 2, 3)

    def fired():
        em.apply("interval", everyone, DT)
        return env.event_mask.tolist()

    assert fired() == [False] * 4  # 0.02 s
    assert fired() == [False] * 4  # 0.04 s
    em.reset(worlds(2))  # world 2 starts a new episode: its timer starts again
    assert fired() == [False] * 4  # 0.06 s
    assert fired() == [False] * 4  # 0.08 s
    assert fired() == [True, True, False, True]  # 0.10 s: the 5th apply
    assert rec.masks[-1].tolist() == [True, True, False, True]
    assert fired() == [False] * 4
    assert fired() == [False, False, True, False]  # world 2: 5 applies after its reset
    assert fired() == [False] * 4
    assert fired() == [False] * 4
    assert fired() == [True, True, False, True]  # 10th apply: 5 after the last firing


def test_an_unknown_event_mode_or_a_bad_interval_is_refused_by_name():
    with pytest.raises(TermConfigError, match="event 'e': mode 'periodic' is not one of"):
        EventManager({"e": EventTermCfg(Recorder(), mode="periodic")}, fake_env())
    for bad in ((4.0, 3.0), (0.0, 1.0), (0.0, 0.0)):  # reversed; zero (the default: no range given)
        with pytest.raises(TermConfigError, match=r"event 'e': interval_range_s must be .*0 < lo <= hi"):
            EventManager({"e": EventTermCfg(Recorder(), mode="interval", interval_range_s=bad)}, fake_env())


class Picky:
    """A class term that looks a named thing up (KeyError) or checks a number (ValueError)."""

    def __init__(self, env, name="a", gain=1.0):
        if name != "a":
            raise KeyError(f"no term {name!r}")
        if gain <= 0:
            raise ValueError(f"gain must be > 0, got {gain}")


@pytest.mark.parametrize(("params", "message"), [
    ({"name": "b"}, "term 't' (Picky): no term 'b'"),  # the KeyError's text, not its repr
    ({"gain": -1.0}, "term 't' (Picky): gain must be > 0, got -1.0"),
])
def test_a_class_term_refusing_its_params_is_a_term_config_error_naming_it(params, message):
    with pytest.raises(TermConfigError, match=re.escape(message) + "$"):
        RewardManager({"t": RewardTermCfg(Picky, weight=1.0, params=params)}, fake_env())


# ------------------------------------------------------------------------------- class terms
class StatefulTerm:
    """A class term: built with its params, called with the env, reset with a mask."""

    instances = []

    def __init__(self, env, gain, offset=0.0):
        self.env, self.gain, self.offset = env, gain, offset
        self.resets = []
        StatefulTerm.instances.append(self)

    def __call__(self, env):
        return torch.full((env.num_envs,), self.gain + self.offset)

    def reset(self, mask):
        self.resets.append(mask.clone())


PARAMS = {"gain": 2.0, "offset": 0.5}
MANAGERS = {
    "reward": lambda env: RewardManager({"t": RewardTermCfg(StatefulTerm, weight=1.0, params=PARAMS)}, env),
    "termination": lambda env: TerminationManager({"t": TerminationTermCfg(StatefulTerm, params=PARAMS)}, env),
    "observation": lambda env: ObservationManager(
        {"g": ObservationGroupCfg({"t": ObservationTermCfg(StatefulTerm, params=PARAMS)})}, env),
    "event": lambda env: EventManager({"t": EventTermCfg(StatefulTerm, params=PARAMS, mode="reset")}, env),
    "curriculum": lambda env: CurriculumManager({"t": CurriculumTermCfg(StatefulTerm, params=PARAMS)}, env),
}


@pytest.mark.parametrize("kind", list(MANAGERS))
def test_a_class_term_is_built_with_its_params_and_reset_with_the_mask(kind):
    StatefulTerm.instances.clear()
    env = fake_env(event_mask=None, curriculum_mask=None)
    manager = MANAGERS[kind](env)
    assert len(StatefulTerm.instances) == 1
    term = StatefulTerm.instances[0]
    assert term.env is env and term.gain == 2.0 and term.offset == 0.5
    mask = worlds(0, 3)
    manager.reset(mask)
    assert len(term.resets) == 1 and term.resets[0].tolist() == mask.tolist()


def test_reward_class_term_value_is_used():
    env = fake_env()
    rm = RewardManager({"t": RewardTermCfg(StatefulTerm, weight=2.0, params=PARAMS)}, env)
    torch.testing.assert_close(rm.compute(DT), torch.full((N,), 2.0 * 2.5 * DT))


class FakeCommand:
    def __init__(self, env, period):
        self.env, self.period = env, period
        self.ended = torch.zeros(env.num_envs, dtype=torch.bool)
        self.resampled, self.resets, self.dts = [], [], []

    def update(self, dt):
        self.dts.append(dt)

    def resample(self, mask):
        self.resampled.append(mask.clone())

    def reset(self, mask):
        self.resets.append(mask.clone())

    def log(self):
        return {"Metrics/fake": torch.tensor(1.0)}


def test_command_manager_resamples_reset_and_ended_worlds():
    env = fake_env()
    cm = CommandManager({"cmd": CommandTermCfg(FakeCommand, params={"period": 4.0})}, env)
    cmd = cm.term("cmd")
    assert isinstance(cmd, FakeCommand) and cmd.period == 4.0
    cm.update(DT)
    assert cmd.dts == [DT]
    cmd.ended = worlds(3)
    cm.resample(worlds(0))
    assert cmd.resampled[-1].tolist() == [True, False, False, True]
    cm.reset(worlds(1))
    assert cmd.resets[-1].tolist() == [False, True, False, False]
    assert cm.log() == {"Metrics/fake": torch.tensor(1.0)}


def test_curriculum_terms_see_the_mask_and_their_values_are_logged():
    seen = []

    def level(env):
        seen.append(env.curriculum_mask.clone())
        return torch.tensor(3.0)

    env = fake_env(curriculum_mask=None)
    cm = CurriculumManager({"level": CurriculumTermCfg(level),
                            "silent": CurriculumTermCfg(lambda env: None)}, env)
    log = cm.compute(worlds(2))
    assert seen[-1].tolist() == [False, False, True, False]
    assert log == {"Curriculum/level": torch.tensor(3.0)}


def test_reward_weight_ramp_scales_the_term_linearly_and_resumes_from_its_state():
    def make():
        env = fake_env(curriculum_mask=None, a=torch.ones(N), b=torch.ones(N))
        env.reward_manager = RewardManager({"a": RewardTermCfg(read("a"), weight=-2.0),
                                            "b": RewardTermCfg(read("b"), weight=1.0)}, env)
        cm = CurriculumManager({"ramp": CurriculumTermCfg(RewardWeightRamp, params={
            "reward": "a", "start": 0.25, "begin_steps": 2, "end_steps": 6})}, env)
        return env, cm

    env, cm = make()
    rewards = [env.reward_manager.compute(DT)[0].item()]  # before any step: the start factor
    factors = []
    for _ in range(8):
        factors.append(cm.compute(worlds())["Curriculum/ramp"].item())
        rewards.append(env.reward_manager.compute(DT)[0].item())
    assert factors == pytest.approx([0.25, 0.25, 0.4375, 0.625, 0.8125, 1.0, 1.0, 1.0])
    assert rewards[0] == pytest.approx((-2.0 * 0.25 + 1.0) * DT)  # term b untouched
    assert rewards[-1] == pytest.approx((-2.0 + 1.0) * DT)
    state = cm.state_dict()
    env2, cm2 = make()
    cm2.load_state_dict(state)
    assert cm2.compute(worlds())["Curriculum/ramp"].item() == 1.0


def test_reward_weight_ramp_refuses_terms_it_cannot_scale():
    env = fake_env(a=torch.ones(N))
    env.reward_manager = RewardManager({"a": RewardTermCfg(read("a"), weight=0.0)}, env)
    with pytest.raises(KeyError, match="weight is 0"):
        RewardWeightRamp(env, reward="a")
    with pytest.raises(KeyError, match="no such term"):
        RewardWeightRamp(env, reward="nope")
    with pytest.raises(ValueError, match="begin_steps < end_steps"):
        RewardWeightRamp(env, reward="a", begin_steps=5, end_steps=5)


# ------------------------------------------------------------------ params and values, checked
def scaled(env, attr, k=1.0):
    return getattr(env, attr) * k


def open_ended(env, attr, **more):
    return getattr(env, attr)


@pytest.mark.parametrize(("term", "message"), [
    (RewardTermCfg(scaled, weight=1.0, params={"attr": "a", "kk": 2.0}),
     "term 'track' (scaled): unknown parameter 'kk'; did you mean 'k'? (parameters: attr, k)"),
    (RewardTermCfg(scaled, weight=1.0, params={"k": 2.0}),
     "term 'track' (scaled): missing a required argument: 'attr'"),
    (RewardTermCfg(Picky, weight=1.0, params={"gian": 2.0}),
     "term 'track' (Picky): unknown parameter 'gian'; did you mean 'gain'? (parameters: name, gain)"),
])
def test_params_that_do_not_fit_the_terms_signature_are_refused_when_it_is_built(term, message):
    """In a config built in Python too (no command-line check before): not a TypeError at the first step."""
    with pytest.raises(TermConfigError, match=re.escape(message) + "$"):
        RewardManager({"track": term}, fake_env(a=torch.ones(N)))
    # a function taking **kwargs takes any keyword
    rm = RewardManager({"t": RewardTermCfg(open_ended, weight=1.0, params={"attr": "a", "anything": 1})},
                       fake_env(a=torch.ones(N)))
    torch.testing.assert_close(rm.compute(DT), torch.full((N,), DT))


def test_a_reward_weight_must_be_given_and_be_a_number():
    with pytest.raises(TypeError, match="missing 1 required keyword-only argument: 'weight'"):
        RewardTermCfg(read("a"))
    for bad in (None, float("nan"), "1"):
        with pytest.raises(TermConfigError, match=f"reward term 'a': weight must be a finite number, got {bad!r}"):
            RewardManager({"a": RewardTermCfg(read("a"), weight=bad)}, fake_env(a=torch.ones(N)))
    import numpy as np  # a number of numpy's is a number

    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=np.float32(2.0))}, fake_env(a=torch.ones(N)))
    torch.testing.assert_close(rm.compute(DT), torch.full((N,), 2.0 * DT))


def per_joint(env):
    return torch.ones(env.num_envs, 18)


def flat_value(env):
    return torch.ones(env.num_envs)


def fell(env):
    return env.fell


@pytest.mark.parametrize(("make", "message"), [
    (lambda env: RewardManager({"a": RewardTermCfg(read("a"), weight=1.0),
                                "joints": RewardTermCfg(per_joint, weight=-1.0)}, env).compute(DT),
     "reward term 'joints' (per_joint) returned shape (4, 18) float32; expected shape (4,): one value per world"),
    (lambda env: ObservationManager({"policy": ObservationGroupCfg({"c": ObservationTermCfg(read("c")),
                                                                    "flat": ObservationTermCfg(flat_value)})},
                                    env).compute(),
     "observation term 'flat' of group 'policy' (flat_value) returned shape (4,) float32; expected shape (4, d): "
     "d values per world"),
    (lambda env: TerminationManager({"fell": TerminationTermCfg(fell)}, env).compute(),
     "termination term 'fell' (fell) returned shape (4,) float32; expected a bool tensor of shape (4,): "
     "one flag per world"),
])
def test_a_term_value_of_the_wrong_shape_or_dtype_is_refused_by_name(make, message):
    env = fake_env(a=torch.ones(N), c=torch.ones(N, 1), fell=torch.tensor([0.0, 1.0, 0.0, 0.0]))
    with pytest.raises(TermConfigError, match=re.escape(message) + "$"):
        make(env)


def test_term_values_are_checked_on_the_first_computation_only(monkeypatch):
    """Later computations (the ones a CUDA graph replays) go without the check."""
    import wbpose.managers.base

    calls = []
    real = wbpose.managers.base.first_value
    for module in ("reward", "termination", "observation"):
        monkeypatch.setattr(f"wbpose.managers.{module}.first_value",
                            lambda *args, **kw: calls.append(args[0].name) or real(*args, **kw))
    env = fake_env(a=torch.ones(N), c=torch.ones(N, 1), fell=worlds(1))
    rm = RewardManager({"a": RewardTermCfg(read("a"), weight=1.0)}, env)
    tm = TerminationManager({"fell": TerminationTermCfg(fell)}, env)
    om = ObservationManager({"policy": ObservationGroupCfg({"c": ObservationTermCfg(read("c"))})}, env)
    for _ in range(3):
        rm.compute(DT), tm.compute(), om.compute()
    assert calls == ["a", "fell", "c"]


def test_an_unknown_command_name_is_refused_with_the_closest_one_and_the_term_that_asked():
    from wbpose.envs import ManagerBasedRLEnv

    def keypoint_error(env, command="ee_pose"):
        return env.command(command).value

    env = fake_env()
    env.command = lambda name: ManagerBasedRLEnv.command(env, name)
    env.command_manager = CommandManager({"ee_pose": CommandTermCfg(FakeCommand, params={"period": 4.0})}, env)
    env.command_manager.term("ee_pose").value = torch.ones(N, 3)
    assert env.command("ee_pose") is env.command_manager.term("ee_pose")
    with pytest.raises(TermConfigError, match=re.escape(
            "no command term 'ee_position'; did you mean 'ee_pose'? (commands: ee_pose)") + "$"):
        env.command("ee_position")
    om = ObservationManager({"policy": ObservationGroupCfg({
        "err": ObservationTermCfg(keypoint_error, params={"command": "ee_position"})})}, env)
    with pytest.raises(TermConfigError, match=re.escape(
            "observation term 'err' of group 'policy' (keypoint_error): no command term 'ee_position'; "
            "did you mean 'ee_pose'? (commands: ee_pose)") + "$"):
        om.compute()


def test_a_resumed_env_steps_eagerly_before_it_captures_its_step():
    """A checkpoint sets common_step_counter far past the eager steps: the managers' first
    computations (their checks) must still run outside the captured graph."""
    from wbpose.envs import ManagerBasedRLEnv

    env = ManagerBasedRLEnv.__new__(ManagerBasedRLEnv)
    captured_at, eager = [], []
    out = ({"policy": torch.zeros(N, 1)},) + tuple(torch.zeros(N) for _ in range(4)) + ({},)

    def capture():
        captured_at.append(len(eager))
        env._graph, env._action_in, env._out = SimpleNamespace(replay=lambda: None), torch.zeros(1), out

    def step_impl(action, full_log):
        eager.append(action)
        env._out = out

    env.cfg, env.device, env._graph, env._graph_wanted = SimpleNamespace(log_interval=24), "cpu", None, True
    env._eager_steps, env.common_step_counter = 0, 19664 * 24  # what a resumed run's checkpoint sets
    env._capture, env._step_impl = capture, step_impl
    for _ in range(5):
        env.step(torch.zeros(1))
    assert len(eager) == ManagerBasedRLEnv._EAGER_STEPS_BEFORE_CAPTURE == 3 and captured_at == [3]


# ------------------------------------------------------------------------- the real env (CPU)
@pytest.fixture(scope="module")
def env():
    from wbpose import tasks
    from wbpose.envs import ManagerBasedRLEnv

    cfg = tasks.get("pose_tracking_flat").env_cfg()
    cfg.scene.num_envs = 4
    cfg.device = "cpu"
    env = ManagerBasedRLEnv(cfg)
    # what the managers believe right after construction, before any test touches the env
    env._test_finished_at_start = (env.reward_manager.finished_once.clone(),
                                   env.termination_manager.finished_once.clone())
    yield env


def restore(env):
    env.reset()
    env.set_training(True)


@pytest.fixture
def fresh(env):
    restore(env)
    yield env
    restore(env)


def zero_action(env):
    return torch.zeros(env.num_envs, env.num_actions)


@pytest.mark.slow
def test_env_a_failure_resets_only_its_world(fresh):
    env = fresh
    env.step(zero_action(env))
    before = env.episode_length_buf.clone()
    assert (before == 1).all()
    # push world 2's base into the ground: its knees hit the floor during the next step
    env.sim.qpos[2, 2] = 0.05
    env.sim.qvel[2, 2] = -5.0
    _, reward, dones, extras = env.step(zero_action(env))
    assert extras["terminated"].tolist() == [False, False, True, False]
    assert not extras["time_outs"].any()
    assert dones.tolist() == [False, False, True, False]
    assert env.episode_length_buf.tolist() == [2, 2, 0, 2]
    # world 2 is back at home, its episode sums and actions cleared
    home_z = env.sim.home_qpos_t[2].item()
    assert env.sim.qpos[2, 2].item() == pytest.approx(home_z)
    assert env.sim.qpos[0, 2].item() != pytest.approx(home_z, abs=1e-7)  # the others went on
    for name, sums in env.reward_manager.episode_sums.items():
        assert sums[2] == 0.0, name
    assert torch.isfinite(reward).all()


def test_env_time_out_is_not_a_failure(fresh):
    env = fresh
    env.episode_length_buf[1] = env.max_episode_length - 1
    _, _, dones, extras = env.step(zero_action(env))
    assert extras["time_outs"].tolist() == [False, True, False, False]
    assert not extras["terminated"][1]
    assert dones[1] and not dones[[0, 2, 3]].any()
    assert env.episode_length_buf.tolist() == [1, 0, 1, 1]
    assert env.termination_manager.last_cause["time_out"][1]


def test_env_observation_noise_only_in_training_and_only_on_the_policy(fresh):
    env = fresh
    env.step(zero_action(env))  # a state that is not exactly the home pose
    om = env.observation_manager
    env.set_training(False)
    o1, o2 = om.compute(), om.compute()
    for g in ("policy", "critic"):
        assert torch.equal(o1[g], o2[g]), g
    # without noise the critic starts with exactly the policy's 54 values
    assert o1["policy"].shape == (4, 54)
    assert torch.equal(o1["critic"][:, :54], o1["policy"])

    env.set_training(True)
    n1, n2 = om.compute(), om.compute()
    assert not torch.equal(n1["policy"], n2["policy"])
    assert torch.equal(n1["critic"], n2["critic"])
    assert torch.equal(n1["critic"], o1["critic"])
    # noise stays within the terms' half-widths (largest: 0.2 on the base angular velocity)
    assert (n1["policy"] - o1["policy"]).abs().max() <= 0.2 + 1e-5
    # the keypoint error and the last action carry no noise
    layout = {r["name"]: r["slice"] for r in om.layout("policy")}
    for name in ("last_action", "keypoint_error"):
        lo, hi = layout[name]
        assert torch.equal(n1["policy"][:, lo:hi], o1["policy"][:, lo:hi]), name


def test_env_reset_takes_a_mask_or_indices_and_leaves_the_other_worlds_alone(fresh):
    env = fresh
    for _ in range(3):
        env.step(zero_action(env))
    cmd = env.command_manager.primary
    index, qpos = cmd.command_index.clone(), env.sim.qpos.clone()
    obs, extras = env.reset(torch.tensor([1, 3]))
    assert env.episode_length_buf.tolist() == [3, 0, 3, 0]
    # a new command in the reset worlds only, and the observation returned is the env's own
    assert (cmd.command_index - index).tolist() == [0, 1, 0, 1]
    assert obs is env.obs_buf and "log" in extras
    assert torch.equal(env.sim.qpos[[0, 2]], qpos[[0, 2]])
    assert not torch.equal(env.sim.qpos[1], qpos[1])
    env.reset(torch.tensor([False, False, True, False]))
    assert env.episode_length_buf.tolist() == [3, 0, 0, 0]
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.reset(torch.ones(3, dtype=torch.bool))
    with pytest.raises(IndexError, match=r"\[0, 4\)"):
        env.reset(torch.tensor([4]))


def test_env_no_world_counts_as_finished_right_after_construction(env):
    reward_finished, termination_finished = env._test_finished_at_start
    assert not reward_finished.any()
    assert not termination_finished.any()


def test_the_first_observation_compute_calls_each_term_once():
    from types import SimpleNamespace

    from wbpose.managers import ObservationGroupCfg, ObservationManager, ObservationTermCfg

    class Counter:
        def __init__(self, env):
            self.calls = 0

        def __call__(self, env):
            self.calls += 1
            return torch.full((2, 1), float(self.calls))

    om = ObservationManager({"policy": ObservationGroupCfg({"c": ObservationTermCfg(Counter)})},
                            SimpleNamespace(num_envs=2, device="cpu"))
    assert om.compute()["policy"][0, 0] == 1.0
    assert om.compute()["policy"][0, 0] == 2.0
    assert om.layout("policy")[0]["slice"] == [0, 1]


def test_a_reward_term_can_opt_out_of_the_dt_factor():
    from types import SimpleNamespace

    from wbpose.managers import RewardManager, RewardTermCfg

    env = SimpleNamespace(num_envs=2, device="cpu", step_dt=0.02, episode_length_buf=torch.zeros(2, dtype=torch.long))
    rm = RewardManager({"per_second": RewardTermCfg(lambda env: torch.ones(2), weight=2.0),
                        "per_step": RewardTermCfg(lambda env: torch.ones(2), weight=3.0, scale_by_dt=False)}, env)
    torch.testing.assert_close(rm.compute(0.02), torch.full((2,), 2.0 * 0.02 + 3.0))
