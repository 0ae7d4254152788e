"""Evaluation rollouts of tasks whose command term brings its own figures.

A command term that defines ``evaluation()`` returns an object with
- ``step(extras, active)``: called after every env step, with the step's extras (``terminated``,
  ``time_outs``, and ``rewards``: the step's reward per world) and the worlds still playing
  (bool per world); it may return a bool per world of those that are done before their
  episodes end (None: none);
- ``summary() -> dict``: the figures, JSON-ready (play.py writes them into its report, with
  ``episodes`` and ``steps`` added);
- ``format(result) -> str``: the table play.py prints;
- optionally ``before_step()`` (what it must read before the step changes it) and
  ``progress() -> str`` (added to the progress line).

play.py runs ``term_rollout`` with it in place of its pose-tracking evaluation
(``wbpose.apps.play.PoseEvaluation``, which the pose task's command has no need to name). A
task whose command has neither gets ``EpisodeEvaluation``: the figures every task has.
"""

from __future__ import annotations

import time
from typing import Any


class RolloutAids:
    """What every rollout does beside its figures: the video's first ``video_steps`` frames, the
    viewer's every frame (``capture``), and a progress line every ``progress_s`` seconds
    (``report``; 0: none)."""

    def __init__(self, recorder=None, video_steps: int = 0, viewer=None, progress_s: float = 0.0):
        self.recorder, self.video_steps, self.viewer, self.progress_s = recorder, video_steps, viewer, progress_s
        self.started = self.last_line = time.monotonic()

    def capture(self, steps: int) -> None:
        if self.recorder is not None and steps <= self.video_steps:
            self.recorder.capture()
        if self.viewer is not None:
            self.viewer.capture()

    def report(self, line) -> None:
        """Print ``line()`` (called only when a line is due: it may read the device) if one is due."""
        if self.progress_s and time.monotonic() - self.last_line >= self.progress_s:
            self.last_line = time.monotonic()
            print(f"  {self.last_line - self.started:.0f} s: {line()}", flush=True)


class EpisodeEvaluation:
    """The figures of any task: the episodes each world finished, how they ended (a time-out or
    the failure terms that ended it), their lengths in seconds and their returns (the sum of the
    step rewards, each already times dt)."""

    def __init__(self, env):
        import torch

        self.env = env
        self.returns = torch.zeros(env.num_envs, device=env.device)
        self.steps = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
        self.episodes: dict[str, list] = {"world": [], "return": [], "length_s": [], "end": []}

    def step(self, extras: dict, active) -> None:
        self.returns += extras["rewards"] * active
        self.steps += active.long()
        ended = (extras["terminated"] | extras["time_outs"]) & active
        worlds = ended.nonzero().flatten()
        if len(worlds):
            causes = self.env.termination_manager.failure_causes(worlds)
            self.episodes["world"] += worlds.tolist()
            self.episodes["return"] += self.returns[worlds].tolist()
            self.episodes["length_s"] += [n * self.env.step_dt for n in self.steps[worlds].tolist()]
            self.episodes["end"] += [c if failed else "time_out"
                                     for c, failed in zip(causes, extras["terminated"][worlds].tolist())]
        self.returns.masked_fill_(ended, 0.0)
        self.steps.masked_fill_(ended, 0)

    def summary(self) -> dict:
        from collections import Counter

        from wbpose.utils.stats import percentiles

        ends = self.episodes["end"]
        return {"failures": sum(e != "time_out" for e in ends), "ends": dict(sorted(Counter(ends).items())),
                "episode_return": percentiles(self.episodes["return"]),
                "episode_length_s": percentiles(self.episodes["length_s"]), "per_episode": self.episodes}

    @staticmethod
    def format(result: dict) -> str:
        ends = ", ".join(f"{k} {n}" for k, n in result["ends"].items()) or "none finished"
        lines = [f"episodes {result['episodes']}   failures {result['failures']}   ends: {ends}",
                 f"{'':<20}{'mean':>10}{'median':>10}{'p90':>10}"]
        for key in ("episode_return", "episode_length_s"):
            s = result[key]
            lines.append(f"{key:<20}" + "".join(f"{s[q]:>10.3f}" for q in ("mean", "median", "p90")))
        return "\n".join(lines)


def evaluation_of(env):
    """The primary command's evaluation object, or None when its term has none."""
    cmd = env.command_manager.primary
    make = getattr(cmd, "evaluation", None)
    return make() if callable(make) else None


def term_rollout(env, act, evaluation, episodes: int, max_steps: int = 0, recorder=None, video_steps: int = 0,
                 viewer=None, progress_s: float = 0.0) -> dict[str, Any]:
    """Run until every world finished ``episodes`` episodes (or ``max_steps``), handing each
    step to ``evaluation``; returns its summary with ``episodes`` and ``steps``."""
    import torch

    env.set_training(False)
    finished = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
    steps = 0
    limit = max_steps or episodes * env.max_episode_length + 1
    obs = env.get_observations()
    aids = RolloutAids(recorder, video_steps, viewer, progress_s)
    before = getattr(evaluation, "before_step", None)
    progress = getattr(evaluation, "progress", None)
    with torch.inference_mode():
        while bool((finished < episodes).any()) and steps < limit:
            if before is not None:
                before()
            obs, rewards, dones, extras = env.step(act(obs))
            steps += 1
            aids.capture(steps)
            active = finished < episodes
            done_early = evaluation.step({**extras, "rewards": rewards}, active)
            if done_early is not None:
                finished += done_early.long()
            finished += (dones & active).long()
            aids.report(lambda: f"step {steps} of at most {limit}, {int(finished.clamp(max=episodes).sum())} of "
                                f"{env.num_envs * episodes} episodes" + (f", {progress()}" if progress else ""))
    return {"episodes": int(finished.clamp(max=episodes).sum()), "steps": steps, **evaluation.summary()}
