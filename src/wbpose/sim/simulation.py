"""N worlds of one MuJoCo model on a Warp device, seen from torch without copies.

``Simulation`` owns the mujoco_warp model and data. Its state is exposed as torch tensors that
alias Warp memory (a write through a view is what the physics reads next). One policy step
advances ``decimation`` substeps and then refreshes kinematics so body and site poses match the
new ``qpos``; on CUDA the whole of it is one captured graph, launched with no host sync.

Torch and Warp share one CUDA stream (torch is pointed at Warp's stream of the device), so
torch work before and after a graph launch is ordered without synchronisation.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import tempfile
from collections.abc import Iterable

import mujoco
import mujoco_warp as mjw
import torch
import warp as wp

from wbpose.config import NON_NEGATIVE, at_least, bounded, positive
from wbpose.contacts import apply_contact_options
from wbpose.robot import RobotCfg
from wbpose.sim.model import CONTACT_GROUPS, contact_layout, home_state
from wbpose.sim.precompile import precompile


def warp_logging(verbose: bool) -> None:
    """Warp's banner and its line per kernel module loaded (a few hundred a run): off unless
    ``verbose`` (the commands' ``verbose=true``, or WBPOSE_VERBOSE=1 in the environment); its
    warnings and errors stay."""
    wp.config.quiet = not verbose
    wp.config.log_level = wp.LOG_INFO if verbose else getattr(wp, "LOG_WARNING", wp.LOG_INFO)


warp_logging(bool(os.environ.get("WBPOSE_VERBOSE")))


_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def init_warp(for_cpu: bool = False) -> None:
    """``wp.init()``; ``for_cpu`` (the command asked for the CPU): without Warp's notice that this
    host has no CUDA driver, which its native library prints on every such host and which would
    otherwise stand before a command's one-line error. Any other line it prints goes through."""
    if not for_cpu:
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 2)
        try:
            wp.init()
        finally:  # what Warp printed goes out whether or not it started, less that one notice
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            kept = [line for line in caught.read().decode(errors="replace").splitlines() if _NO_DRIVER not in line]
            if kept:
                sys.stderr.write("\n".join(kept) + "\n")

# Overflow bits that mean the world's physics is no longer trustworthy. Solver iteration limits
# (ITERATIONS, LS_ITERATIONS) only say the solver stopped early: not a failure.
_FAILURE_OVERFLOW = int(
    mjw.OverflowType.NEFC
    | mjw.OverflowType.NJMAX_NNZ
    | mjw.OverflowType.BROADPHASE
    | mjw.OverflowType.NARROWPHASE
    | mjw.OverflowType.CCD
    | mjw.OverflowType.HFIELD
)

# Model fields derived from mass and inertia by set_const: batched together with them.
_DERIVED_FIELDS = {
    "body_mass": ("body_subtreemass", "body_invweight0", "dof_invweight0", "tendon_invweight0", "actuator_acc0"),
    "body_inertia": ("body_invweight0", "dof_invweight0", "tendon_invweight0", "actuator_acc0"),
}

_DATA_VIEWS = (
    "qpos", "qvel", "qacc", "ctrl", "act", "qfrc_actuator", "actuator_force", "xpos", "xquat",
    "xipos", "site_xpos", "sensordata", "xfrc_applied", "qfrc_applied", "time",
)


BACKENDS = ("warp", "mujoco")
BROADPHASES = ("auto", "nxn", "sap_tile", "sap_segmented")


@dataclasses.dataclass
class SimCfg:
    """The physics settings of a simulation: what ``env.sim.<field>=`` sets.

    How many worlds and on which device are not settings of the physics: the env passes its
    ``num_envs`` and ``device`` to ``Simulation`` (whose arguments they are), so ``env.sim`` has
    no second key for either. A script or test that builds one simulation may also give them,
    and ``per_world_fields``, to the constructor, ``SimCfg(num_worlds=8, device="cpu")``: they
    are init-only values (``dataclasses.InitVar``), kept on the instance but not fields, so
    they stay out of the config's keys and of a run's ``params/env.yaml``.
    """

    timestep: float = positive(0.005)
    decimation: int = at_least(1, 4)
    """Physics substeps per policy step: the policy runs at 1 / (timestep * decimation) Hz,
    50 Hz by default."""
    nconmax: int = at_least(1, 32)
    """Contacts per world (mujoco_warp allocates nconmax * num_worlds for all worlds)."""
    njmax: int = at_least(1, 160)
    """Constraint rows per world."""
    iterations: int = at_least(1, 10)
    ls_iterations: int = at_least(1, 20)
    cone: str | None = None
    """The friction cone, "pyramidal" or "elliptic"; None: the robot MJCF's (ALMA: pyramidal)."""
    impratio: float | None = positive(None)
    """Frictional-to-normal contact impedance ratio (> 0); None: the robot MJCF's (ALMA: 100).
    MuJoCo's XML reference advises against high values with pyramidal cones."""
    max_speed: float = positive(1000.0)
    """A world any of whose qvel entries (m/s, rad/s) exceeds this has diverged: unstable(); the
    env resets it and counts it as diverged."""
    max_base_speed: float = positive(20.0)
    """A world whose base moves faster than this (m/s) was thrown by the contact solver:
    unstable(). No fall the terrains allow comes near it (a 2 m drop lands at 6.3 m/s; the
    shipped policy's training-like rollouts peak at 1.5 m/s), while training logged worlds whose
    EE stayed 100-450 m from its target for a whole command without passing max_speed."""
    broadphase: str = "auto"
    """mujoco_warp's broad phase, "auto" (its own choice: all pairs below 250 000 candidate
    geom pairs, else sweep and prune), "nxn", "sap_tile" or "sap_segmented". The all-pairs test
    costs per world the robot's geoms times the terrain's: on a terrain of thousands of boxes
    (``env.scene.terrain.geometry=primitives``) it is the step's largest part (docs/benchmarks.md)."""
    backend: str = "warp"
    """Who steps the physics: "warp" (mujoco_warp, any device) or "mujoco" (C MuJoCo on the
    host threads, device cpu only: several times faster than mujoco_warp's kernels on CPU cores;
    wbpose.sim.host). The state lives in mujoco_warp's Data either way."""
    threads: int = bounded(0, NON_NEGATIVE)
    """Host threads of the mujoco backend; 0: one per CPU core this process may use."""
    compile_threads: int = bounded(0, NON_NEGATIVE)
    """Threads that compile the Warp kernel modules of a step before its first launch
    (wbpose.sim.precompile); 0: one per CPU core this process may use, 1: none, each module
    compiled at its first launch, one after another (Warp's own way)."""
    cuda_graph: bool = True
    """Capture the physics step in a CUDA graph (on CUDA devices; nothing to capture on the CPU)."""
    graph_env_step: bool = True
    """Read by the env, not by Simulation: on CUDA, capture the whole env step (physics + every
    manager) in one CUDA graph after a few eager steps; the Python work per step is then one
    replay."""

    num_worlds: dataclasses.InitVar[int | None] = None
    """Init-only (see the class docstring); Simulation's argument of the same name wins."""
    device: dataclasses.InitVar[str | None] = None
    """Init-only: "cuda", "cuda:<i>" or "cpu"; None picks CUDA when available (the CPU for
    the mujoco backend)."""
    per_world_fields: dataclasses.InitVar[tuple[str, ...]] = ()
    """Init-only: model fields given one value per world from the start (e.g. body_mass,
    body_inertia)."""

    def __post_init__(self, num_worlds, device, per_world_fields):
        # kept under their own names, so that dataclasses.replace carries them over
        self.num_worlds, self.device, self.per_world_fields = num_worlds, device, tuple(per_world_fields)


# nothing differentiates through the physics here: no adjoint to generate and compile
@wp.kernel(enable_backward=False)
def _dc_motor_forcerange(
    qvel: wp.array2d(dtype=float),
    actuator: wp.array(dtype=int),
    dof: wp.array(dtype=int),
    saturation: wp.array(dtype=float),
    effort: wp.array(dtype=float),
    velocity: wp.array(dtype=float),
    forcerange: wp.array2d(dtype=wp.vec2),
):
    """The torque-speed line of a DC motor as each world's actuator force range (RobotCfg's
    ``saturation_effort``), from the joint speeds at the start of the substep."""
    world, k = wp.tid()
    ratio = qvel[world, dof[k]] / velocity[k]
    low = wp.clamp(saturation[k] * (-1.0 - ratio), -effort[k], 0.0)
    high = wp.clamp(saturation[k] * (1.0 - ratio), 0.0, effort[k])
    forcerange[world, actuator[k]] = wp.vec2(low, high)


def resolve_device(device: str | None) -> str:
    """A Warp device name; an unknown one lists the valid choices."""
    names = [d.alias for d in wp.get_devices()]
    if device is None:
        return "cuda:0" if wp.is_cuda_available() else "cpu"
    name = "cuda:0" if device == "cuda" else device
    if name not in names:
        choices = ", ".join(["cuda"] * wp.is_cuda_available() + names)
        raise ValueError(f"unknown device {device!r}; valid choices: {choices}")
    return name


def apply_sim_options(mjm: mujoco.MjModel, cfg: SimCfg) -> None:
    """Set the solver and contact options of ``cfg`` on a compiled model (in place): what
    ``Simulation`` steps with, and what robots/<name>/scene.xml is checked against."""
    mjm.opt.timestep = cfg.timestep
    mjm.opt.iterations = cfg.iterations
    mjm.opt.ls_iterations = cfg.ls_iterations
    apply_contact_options(mjm, cfg.cone, cfg.impratio)


class Simulation:
    """``num_worlds`` worlds of ``mjm`` on ``device`` (None: CUDA when available, the CPU for the
    mujoco backend), stepped by ``cfg``'s settings; ``per_world_fields`` are model fields given
    one value per world from the start. Arguments left at None take ``cfg``'s init-only values
    (``SimCfg(num_worlds=...)``), then 1 world, automatic device and no per-world fields."""

    def __init__(self, mjm: mujoco.MjModel, robot: RobotCfg, cfg: SimCfg | None = None, *,
                 num_worlds: int | None = None, device: str | None = None,
                 per_world_fields: Iterable[str] | None = None):
        self.cfg = cfg = cfg or SimCfg()
        if num_worlds is None:
            num_worlds = getattr(cfg, "num_worlds", None)
        n = 1 if num_worlds is None else int(num_worlds)
        if device is None:
            device = getattr(cfg, "device", None)
        if per_world_fields is None:
            per_world_fields = getattr(cfg, "per_world_fields", ())
        if n < 1 or cfg.decimation < 1:
            raise ValueError("num_worlds and decimation must be >= 1")
        if cfg.backend not in BACKENDS:
            raise ValueError(f"unknown physics backend {cfg.backend!r}; choose from {', '.join(BACKENDS)}")
        if cfg.broadphase not in BROADPHASES:
            raise ValueError(f"unknown broadphase {cfg.broadphase!r}; choose from {', '.join(BROADPHASES)}")
        self.robot = robot
        self.mjm = mjm
        apply_sim_options(mjm, cfg)
        self.device = resolve_device(device or ("cpu" if cfg.backend == "mujoco" else None))
        self.torch_device = torch.device(self.device)
        self.num_worlds = n
        if cfg.backend == "mujoco" and self.device != "cpu":
            raise ValueError(f"the mujoco backend steps on the host: device must be cpu, not {self.device!r}")
        self.use_graph = self.device.startswith("cuda") and bool(cfg.cuda_graph)

        self.home_qpos, self.home_qvel, self.home_ctrl = home_state(mjm, robot)
        batch = {"actuator_forcerange": n} if robot.dc_motor_joints else {}
        for name in per_world_fields:
            for field in (name, *_DERIVED_FIELDS.get(name, ())):
                batch[field] = n
        self.batched_fields = set(batch)
        """Model fields holding one value per world."""
        with wp.ScopedDevice(self.device):
            try:
                self.model = mjw.put_model(mjm, batch_sizes=batch)
            except ValueError as exc:
                raise ValueError(f"per_world_fields: {exc}") from None
            self.model.opt.warn_overflow = 0  # reported per world by overflowed(), not printed
            if cfg.broadphase != "auto":  # the candidate pairs are the same for each; only the search differs
                self.model.opt.broadphase = mjw.BroadphaseType[cfg.broadphase.upper()]
            # every world starts at home through reset() below; capacity is checked per step
            self.data = mjw.make_data(mjm, nworld=n, nconmax=cfg.nconmax, njmax=cfg.njmax)
            self._reset_mask = wp.zeros(n, dtype=bool)
            self._dc_motor = self._dc_motor_inputs(mjm, robot)
        if self.device.startswith("cuda"):
            # One stream for both: torch kernels and Warp graphs are then ordered with no sync.
            torch.cuda.set_device(self.torch_device)
            torch.cuda.set_stream(wp.stream_to_torch(wp.get_stream(self.device)))

        self._views: dict[str, torch.Tensor] = {}
        for name in _DATA_VIEWS:
            self._views[name] = wp.to_torch(getattr(self.data, name))
        self._overflow = wp.to_torch(self.data.overflow)
        self._reset_mask_t = wp.to_torch(self._reset_mask)
        self.home_qpos_t = torch.as_tensor(self.home_qpos, dtype=torch.float32, device=self.torch_device)
        self._home_qvel_t = torch.as_tensor(self.home_qvel, dtype=torch.float32, device=self.torch_device)
        self._home_ctrl_t = torch.as_tensor(self.home_ctrl, dtype=torch.float32, device=self.torch_device)
        self._layout = contact_layout(mjm, robot)
        self._graphs: dict[str, object] = {}
        self._precompiled: set[str] = set()
        self._in_outer_capture = False

        self.ee_body_id = mjm.body(robot.ee_body).id
        self.base_body_id = mjm.body(robot.base_body).id
        self.ee_site_id = mjm.site(robot.ee_site).id
        self.foot_site_ids = [mjm.site(s).id for s in robot.foot_sites]
        self._host = None
        if cfg.backend == "mujoco":
            from wbpose.sim.host import HostStepper

            self._host = HostStepper(self, cfg.threads, failure_bit=int(mjw.OverflowType.NEFC))
        self.reset(torch.ones(n, dtype=torch.bool, device=self.torch_device))

    # ---------------------------------------------------------------- views
    @property
    def qpos(self) -> torch.Tensor:
        return self._views["qpos"]

    @property
    def qvel(self) -> torch.Tensor:
        return self._views["qvel"]

    @property
    def ctrl(self) -> torch.Tensor:
        return self._views["ctrl"]

    @property
    def sensordata(self) -> torch.Tensor:
        return self._views["sensordata"]

    def view(self, name: str) -> torch.Tensor:
        """A zero-copy torch view of a mujoco_warp Data field (qacc, xpos, site_xpos, ...)."""
        if name not in self._views:
            arr = getattr(self.data, name, None)
            if not isinstance(arr, wp.array):
                raise KeyError(f"Data has no array field {name!r}")
            self._views[name] = wp.to_torch(arr)
        return self._views[name]

    def sensor(self, name: str) -> torch.Tensor:
        """The (num_worlds, dim) slice of sensordata of a named sensor (a view)."""
        sid = mujoco.mj_name2id(self.mjm, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0:
            raise KeyError(f"no sensor named {name!r}")
        adr, dim = int(self.mjm.sensor_adr[sid]), int(self.mjm.sensor_dim[sid])
        return self.sensordata[:, adr:adr + dim]

    def contact_forces(self, group: str) -> torch.Tensor:
        """Net contact force with the ground, world frame, (num_worlds, n_geoms, 3), a view.

        ``group`` is one of feet, knees, base, in the order of the RobotCfg's geom lists.
        """
        if group not in CONTACT_GROUPS:
            raise KeyError(f"unknown contact group {group!r}; choose from {', '.join(CONTACT_GROUPS)}")
        a, k = self._layout.start[group], self._layout.count[group]
        return self.sensordata[:, a:a + 4 * k].view(self.num_worlds, k, 4)[..., 1:]

    # ---------------------------------------------------------------- model fields
    def model_field(self, name: str) -> torch.Tensor:
        """A torch view of a mujoco_warp Model field; leading dim 1 unless batched per world."""
        arr = getattr(self.model, name, None)
        if not isinstance(arr, wp.array):
            raise KeyError(f"Model has no array field {name!r}")
        return wp.to_torch(arr)

    def set_model_field(self, name: str, values: torch.Tensor) -> None:
        """Give ``name`` one value per world (batching it if it was shared), then propagate.

        Replacing a shared array by a batched one invalidates captured graphs: they are
        captured again at the next launch. Mass and inertia changes run set_const so derived
        quantities (subtree mass, inverse weights) follow.
        """
        fields = (name, *_DERIVED_FIELDS.get(name, ()))
        for field in fields:
            arr = getattr(self.model, field, None)
            if not isinstance(arr, wp.array):
                if field == name:
                    raise KeyError(f"Model has no array field {name!r}")
                continue
            if arr.shape[0] != self.num_worlds:
                if arr.shape[0] != 1:
                    raise ValueError(f"model field {field!r} has leading dim {arr.shape[0]}, cannot batch it")
                tiled = wp.clone(arr).numpy().repeat(self.num_worlds, axis=0)
                setattr(self.model, field, wp.array(tiled, dtype=arr.dtype, device=self.device))
                self._graphs.clear()
                self.batched_fields.add(field)
                if self._host is not None:
                    self._host.refresh_model_fields()
        view = self.model_field(name)
        view.copy_(values.to(view.device, view.dtype).reshape(view.shape))
        if name in _DERIVED_FIELDS:
            with wp.ScopedDevice(self.device):
                mjw.set_const(self.model, self.data)

    # ---------------------------------------------------------------- stepping
    def _launch(self, key: str, fn) -> None:
        """Run ``fn`` (Warp launches only) on the device: plainly, or as a cached CUDA graph."""
        with wp.ScopedDevice(self.device):
            if key not in self._precompiled and not self._in_outer_capture:
                # a first step would otherwise compile its ~60 modules one at a time, each at
                # its first launch: found by a dry run, they compile side by side first
                self._precompiled.add(key)
                precompile(fn, self.device, self.cfg.compile_threads or None)
            if not self.use_graph or self._in_outer_capture:
                fn()  # plain launches; inside an outer capture they are recorded into it
                return
            graph = self._graphs.get(key)
            if graph is None:
                fn()  # this call's work, done eagerly: it also loads the kernels' modules
                with wp.ScopedCapture() as capture:  # records for the next calls, runs nothing
                    fn()
                self._graphs[key] = capture.graph
                return
            wp.capture_launch(graph)

    def _dc_motor_inputs(self, mjm: mujoco.MjModel, robot: RobotCfg) -> list | None:
        """_dc_motor_forcerange's per-motor inputs: actuator ids, dof addresses, saturation,
        effort and velocity limits (None when no joint has the motor model)."""
        names = [robot.joint_names[i] for i in robot.dc_motor_joints]
        if not names:
            return None
        ints = ([mjm.actuator(j).id for j in names], [int(mjm.jnt_dofadr[mjm.joint(j).id]) for j in names])
        return [*(wp.array(x, dtype=int) for x in ints), *(wp.array(x, dtype=float) for x in robot.dc_motor_params)]

    def _step_fn(self) -> None:
        self.data.overflow.zero_()
        for _ in range(self.cfg.decimation):
            if self._dc_motor is not None:  # dim: worlds x motors
                wp.launch(_dc_motor_forcerange, dim=(self.num_worlds, self._dc_motor[0].shape[0]),
                          inputs=[self.data.qvel, *self._dc_motor, self.model.actuator_forcerange])
            mjw.step(self.model, self.data)
        # step() leaves xpos & co at the pre-integration state: bring poses up to the new qpos.
        mjw.kinematics(self.model, self.data)

    @contextlib.contextmanager
    def outer_capture(self):
        """Let a CUDA graph captured by torch record the physics as plain kernel launches.

        Use inside ``torch.cuda.graph(g, stream=torch.cuda.current_stream())``: Warp is told
        the capture is external, and no Warp graph is launched inside it.
        """
        if not self.device.startswith("cuda"):
            raise RuntimeError("outer_capture needs a CUDA device")
        stream = wp.get_stream(self.device)
        self._in_outer_capture = True
        wp.capture_begin(device=self.device, stream=stream, external=True)
        try:
            yield
        finally:
            wp.capture_end(device=self.device, stream=stream)
            self._in_outer_capture = False

    def step(self) -> None:
        """Advance ``decimation`` physics substeps (one graph launch on CUDA)."""
        if self._host is not None:
            self._host.step(self.cfg.decimation, self.cfg.timestep)
            return
        self._launch("step", self._step_fn)

    def forward(self) -> None:
        """Recompute everything derived from the current state (positions, contacts, sensors)."""
        self._launch("forward", lambda: mjw.forward(self.model, self.data))

    def reset(
        self,
        mask: torch.Tensor,
        qpos: torch.Tensor | None = None,
        qvel: torch.Tensor | None = None,
        ctrl: torch.Tensor | None = None,
    ) -> None:
        """Reset the worlds where ``mask`` is true to (qpos, qvel, ctrl); home when not given.

        ``qpos`` etc. are full-size (num_worlds, ...) tensors: rows of worlds not in the mask
        are ignored, so no index lists (and no host sync) are needed.
        """
        mask = mask.to(self.torch_device, torch.bool)
        self._reset_mask_t.copy_(mask)
        self._launch("reset", lambda: mjw.reset_data(self.model, self.data, reset=self._reset_mask))
        m = mask[:, None]
        for name, new, home in (("qpos", qpos, self.home_qpos_t), ("qvel", qvel, self._home_qvel_t),
                                ("ctrl", ctrl, self._home_ctrl_t)):
            view = self._views[name]
            src = home.expand_as(view) if new is None else new.to(view.device, view.dtype)
            view.copy_(torch.where(m, src, view))
        self._overflow.masked_fill_(mask, 0)
        self._launch("kinematics", lambda: mjw.kinematics(self.model, self.data))

    # ---------------------------------------------------------------- health
    def _finite_pos_acc(self) -> torch.Tensor:
        return torch.isfinite(self.qpos).all(1) & torch.isfinite(self._views["qacc"]).all(1)

    def nonfinite(self) -> torch.Tensor:
        """(num_worlds,) bool: worlds whose qpos, qvel or qacc hold NaN or inf."""
        return ~(self._finite_pos_acc() & torch.isfinite(self.qvel).all(1))

    def arm_body_contact(self) -> torch.Tensor:
        """(num_worlds,) bool: whether an arm geom touches the trunk, a leg or another arm link
        among the contacts of the last substep (``wbpose.robot.arm_and_body_geoms``; the ground
        is neither). For evaluations: on mujoco_warp it reads the contact arrays with no host
        sync; the mujoco backend records it per world only once asked, so its first call
        returns no contact."""
        if not hasattr(self, "_arm_body_pairs"):
            from wbpose.robot import arm_and_body_geoms

            arm, body = arm_and_body_geoms(self.mjm, self.ee_site_id)
            pairs = (arm[:, None] & (body | arm)[None, :]) | (body[:, None] & arm[None, :])
            self._arm_body_pairs = torch.as_tensor(pairs, device=self.torch_device)
            self._arm_body_out = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.torch_device)
            if self._host is not None:
                self._host.watch_pairs(pairs)
            else:  # views of the contact arrays, made once: a reward may read them inside a captured step
                c = self.data.contact
                self._contact_views = (wp.to_torch(c.geom), wp.to_torch(c.worldid), wp.to_torch(self.data.nacon))
                self._contact_slots = torch.arange(c.geom.shape[0], device=self.torch_device)
                self._arm_body_touching = torch.zeros(self.num_worlds, dtype=torch.uint8, device=self.torch_device)
        if self._host is not None:
            self._arm_body_out.copy_(torch.from_numpy(self._host.watched))
            return self._arm_body_out
        geom, world, nacon = self._contact_views
        geom = geom.long()  # -1 for a flex: no geom of the robot
        world = world.long().clamp(0, self.num_worlds - 1)
        listed = self._contact_slots < nacon.long()
        hit = listed & (geom >= 0).all(1) & self._arm_body_pairs[geom[:, 0].clamp(min=0), geom[:, 1].clamp(min=0)]
        touching = self._arm_body_touching.zero_()
        touching.scatter_reduce_(0, world, hit.to(torch.uint8), reduce="amax")
        return torch.ne(touching, 0, out=self._arm_body_out)

    def overflowed(self) -> torch.Tensor:
        """(num_worlds,) bool: worlds whose last step ran out of contact or constraint capacity."""
        return (self._overflow & _FAILURE_OVERFLOW) != 0

    def unstable(self) -> torch.Tensor:
        """Worlds to reset and count: non-finite, diverging or thrown state, or capacity overflow."""
        # a NaN or inf speed fails the bounds as a diverging one does
        speeds_ok = (self.qvel.abs() <= self.cfg.max_speed).all(1)
        speeds_ok &= self.qvel[:, :3].square().sum(1) <= self.cfg.max_base_speed ** 2  # the free base's
        return ~(speeds_ok & self._finite_pos_acc()) | self.overflowed()

    # ---------------------------------------------------------------- helpers
    @property
    def step_dt(self) -> float:
        return self.cfg.timestep * self.cfg.decimation

    def joint_qpos_slice(self) -> slice:
        """Columns of qpos holding the actuated joints (after the 7 of the free base)."""
        return slice(7, 7 + self.robot.num_joints)

    def joint_qvel_slice(self) -> slice:
        return slice(6, 6 + self.robot.num_joints)


def make_simulation(robot: RobotCfg, cfg: SimCfg | None = None, terrain=None, **worlds) -> Simulation:
    """Build the model (robot + ground or terrain) and put it on the device; ``worlds``:
    Simulation's num_worlds, device and per_world_fields."""
    from wbpose.sim.model import build_model

    return Simulation(build_model(robot, terrain), robot, cfg, **worlds)


def worlds_with(values: Iterable[int], num_worlds: int, device) -> torch.Tensor:
    """A boolean world mask with the given indices set (a convenience for tests and scripts)."""
    mask = torch.zeros(num_worlds, dtype=torch.bool, device=device)
    mask[list(values)] = True
    return mask


__all__ = ["SimCfg", "Simulation", "make_simulation", "resolve_device", "worlds_with"]
