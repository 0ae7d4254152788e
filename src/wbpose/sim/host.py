"""C MuJoCo stepping of a Simulation's worlds on the host: the ``mujoco`` physics backend.

On Warp's ``cpu`` device mujoco_warp runs its GPU kernels one thread per world and spends most
of a CPU training step there (about 390 ms of a 512-world pose_tracking step on 2 cores). C
MuJoCo steps the same model in 13-30 us per world and substep. ``HostStepper`` keeps every
world's state where the rest of the library reads it, the mujoco_warp Data on the ``cpu`` device
(so views, resets, events and the managers' kernels are unchanged), and advances it by loading
one world at a time into a thread's MjData: state in (``qpos``, ``qvel``, ``act``, ``ctrl``,
applied forces, solver warm start, time), ``decimation`` calls of ``mj_step``, kinematics,
results out (the fields ``Simulation`` exposes). Per-world model fields (the EE payload's mass
and inertia with what set_const derives from them, the DC motors' force range) are written into
the thread's MjModel before each world.

The worlds are split over threads; ``mj_step`` releases the GIL, so the physics of two worlds
runs in parallel while Python copies a third. Float64 in C, float32 in the views: a world's
state is rounded to float32 after every policy step (mujoco_warp computes in float32 throughout).

A world whose state went bad (C MuJoCo's BADQPOS, BADQVEL or BADQACC warning: C MuJoCo then
resets that world to qpos0 itself) is flagged as overflowed, so ``Simulation.unstable()`` resets
and counts it as it does a mujoco_warp capacity overflow.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

# Data fields loaded into C MuJoCo before a world's step (the integration state and its inputs).
STATE_IN = ("qpos", "qvel", "act", "ctrl", "qfrc_applied", "xfrc_applied", "qacc_warmstart")
# Data fields written back after it: what Simulation exposes (views, sensors, contact forces).
STATE_OUT = ("qpos", "qvel", "act", "qacc", "qacc_warmstart", "qfrc_actuator", "actuator_force",
             "xpos", "xquat", "xipos", "site_xpos", "sensordata")


def default_threads() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


class HostStepper:
    """Advances the worlds of ``sim`` (a Simulation on Warp's cpu device) with C MuJoCo."""

    def __init__(self, sim, threads: int = 0, failure_bit: int = 1):
        self.sim = sim  # on Warp's cpu device: Simulation checks it
        self.failure_bit = int(failure_bit)
        self.threads = max(1, min(int(threads) or default_threads(), sim.num_worlds))
        mjm = sim.mjm
        self._models = [copy.deepcopy(mjm) for _ in range(self.threads)]
        self._datas = [mujoco.MjData(m) for m in self._models]
        n = sim.num_worlds
        bounds = np.linspace(0, n, self.threads + 1).astype(int)
        self._chunks = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        # C MuJoCo resets a world to qpos0 itself when its state goes bad: these warnings say so
        self._bad_state = [int(getattr(mujoco.mjtWarning, w)) for w in ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")]
        self._time = sim.view("time").numpy()
        self._in = {k: self._host(k) for k in STATE_IN}
        self._out = {k: self._host(k) for k in STATE_OUT}
        self._overflow = sim._overflow.numpy()
        self._dc = None
        if sim._dc_motor is not None:
            act, dof, sat, eff, vel = (a.numpy().astype(np.float64) for a in sim._dc_motor)
            act, dof = act.astype(np.int64), dof.astype(np.int64)
            if not np.array_equal(act, np.arange(act[0], act[0] + len(act))):
                raise ValueError("the mujoco backend needs the DC-motor actuators in one contiguous block")
            zero = np.zeros_like(eff)
            # low, high = saturation * (-+1 - qvel / velocity) = (saturation / velocity) * (-+velocity - qvel),
            # clamped to [-effort, 0] and [0, effort]: Simulation's _dc_motor_forcerange kernel
            self._dc = (slice(int(act[0]), int(act[0]) + len(act)), dof, np.stack([-vel, vel]), sat / vel,
                        (np.stack([-eff, zero]), np.stack([zero, eff])))
        self._pairs = None
        self.watched = np.zeros(n, dtype=bool)
        """Per world: whether a watched geom pair was among the last substep's contacts."""
        self.refresh_model_fields()

    def watch_pairs(self, pairs: np.ndarray) -> None:
        """Record after every step, per world, whether any contact is between geoms i, j with
        ``pairs[i, j]`` ((ngeom, ngeom) bool) in ``watched``. Off until asked: the check is a
        Python call per world and step, training does not need it."""
        self._pairs = np.asarray(pairs, dtype=bool)

    def _host(self, name: str) -> np.ndarray:
        """A (num_worlds, size) float numpy view of a Data field (aliases the Warp memory)."""
        view = self.sim.view(name).numpy()
        return view.reshape(self.sim.num_worlds, -1)

    def refresh_model_fields(self) -> None:
        """Pick up the Model fields that hold one value per world (call after batching one)."""
        fields = []
        for name in sorted(self.sim.batched_fields):
            if name == "actuator_forcerange" and self._dc is not None:
                continue  # computed per substep from the joint speeds
            host = self.sim.model_field(name).numpy().reshape(self.sim.num_worlds, -1)
            if host.shape[1] != getattr(self._models[0], name).size:
                raise ValueError(f"model field {name!r}: {host.shape[1]} values per world, C MuJoCo has "
                                 f"{getattr(self._models[0], name).size}")
            if host.shape[1]:
                fields.append((name, host))
        # per thread, (destination, source) pairs bound once: MjModel / MjData views alias C memory
        self._bindings = []
        for m, d in zip(self._models, self._datas, strict=True):
            loads = [(getattr(m, name).reshape(-1), host) for name, host in fields]
            loads += [(getattr(d, name).reshape(-1), self._in[name]) for name in STATE_IN if self._in[name].shape[1]]
            saves = [(self._out[name], getattr(d, name).reshape(-1)) for name in STATE_OUT if self._out[name].shape[1]]
            self._bindings.append((loads, saves, [d.warning[i] for i in self._bad_state]))

    def step(self, decimation: int, timestep: float) -> None:
        self._overflow[:] = 0
        if self._pool is None:
            self._run(0, *self._chunks[0], decimation)
        else:
            for f in [self._pool.submit(self._run, i, a, b, decimation) for i, (a, b) in enumerate(self._chunks)]:
                f.result()
        self._time += decimation * timestep

    def _run(self, thread: int, start: int, stop: int, decimation: int) -> None:
        m, d = self._models[thread], self._datas[thread]
        loads, saves, warnings = self._bindings[thread]
        step, kinematics, copyto = mujoco.mj_step, mujoco.mj_kinematics, np.copyto
        dc = self._dc
        if dc is not None:
            act, dof, speeds, scale, bounds = dc
            qvel, tmp = d.qvel, np.empty((2, len(dof)))
            forcerange = m.actuator_forcerange[act]  # a view: the motors' actuators are a contiguous block
        for w in range(start, stop):
            for dst, src in loads:
                copyto(dst, src[w])
            for warn in warnings:  # C MuJoCo's reset of a bad world leaves its warning's count at 1
                warn.number = 0
            for _ in range(decimation):
                if dc is not None:  # the torque-speed line from the joint speeds at the substep's start
                    np.subtract(speeds, qvel[dof], out=tmp)
                    tmp *= scale
                    np.clip(tmp, bounds[0], bounds[1], out=tmp)
                    forcerange[...] = tmp.T
                step(m, d)
            kinematics(m, d)
            if any(warn.number for warn in warnings):
                self._overflow[w] |= self.failure_bit
            for dst, src in saves:
                copyto(dst[w], src)
            if self._pairs is not None:
                ncon = d.ncon
                self.watched[w] = ncon > 0 and bool(self._pairs[d.contact.geom1[:ncon], d.contact.geom2[:ncon]].any())


__all__ = ["STATE_IN", "STATE_OUT", "HostStepper", "default_threads"]
