"""Why the exported pose-tracking policy ends some commands far off: the tail of its errors on C MuJoCo.

Runs the policy alone (no command integrator) through deploy.py's harness (wbpose.apps.deploy: the same
robot model, observation, motor model and target sampler, episodes of 3 sampled targets from a
standing reset) with instruments added, and asks these questions of every command that ends more
than ``far_cm`` off (window position error, as deploy.py reports it):

1. ``run``: what the robot is doing at the end of it. Each far command is put in one class, first
   match wins: *fell* (base tilted past 60 deg, or a thigh/knee or the trunk touching the ground
   during the command: training's terminations), *arm-body contact* (an arm geom touching the trunk,
   a leg or another arm link at the command's end, with the contact's normal force), *saturated*
   (a drive at its force limit for more than half of the last second; the leg limits follow
   policy.json's torque-speed line), *joint limit* (an arm or HAA joint within 0.03 rad of its range),
   or *none*. Every flag is kept as well, so the classes can be crossed.
2. ``ik``: is the target reachable at all? A whole-body inverse kinematics from the stuck state
   (scipy least_squares; unknowns: base position and rotation and the 18 joints within their
   ranges; residuals: the 3 cube keypoints on the target, the feet held where they are, no
   penetration between the arm and the body or ground, nor between the trunk/thighs/shanks and the
   ground (mj_geomDistance), the arm's gravity torques (mj_rne at rest, optional payload on the EE
   body) within the drives' limits, the centre of mass over the feet's polygon), from several seeds:
   the stuck state, standing at q_def, the workspace pose's own arm angles with the sampled body
   transform, and the state a standing-reset run of the same target ended in. Reachable: some seed
   ends within 1 cm / 3 deg with the feet within 1 cm, no pair closer than -2 mm, the arm's torques
   within limits and the centre of mass inside the feet. Reached commands are solved too, as a
   control of the solver.
3. ``rerun``: each far command's target again as the first command of a fresh episode (standing
   reset), then the pair (previous target, target) from a standing reset, then (not for falls) the
   stuck state held 4 s longer; ``summary`` sets where the previous targets of far commands lay
   against those of all commands. Falls are rerun too; commands after a fall in the same episode
   (deploy does not end it) are left out.
4. ``prims``: the model's collision primitives (robots/alma/alma.xml) beside the real robot's
   (ANYmal D URDF collision bodies, Duatic's DynaArm URDF collision cylinders), and for each
   primitive how many far commands end touching it.
5. ``geoms``: the stuck commands again, each replayed in its own episode from the reset, on models
   whose primitives differ (an ISO 9409-1-50 flange, every arm primitive 1 cm thinner, the trunk
   as ANYmal D's URDF has it with its HAA drives): does a primitive's size make the jam?
6. ``trace``: one command step by step (tilt, height, EE error, arm joints, drives at their limits,
   contacts), e.g. to see a fall happen.

``summary`` prints the tables from the JSON files the stages write (and writes summary.json);
``all`` runs every stage but ``trace``. Outputs go to ``out=`` (run_s<seed>.json, rerun_s<seed>.json,
ik_s<seed>.json, prims.json, geoms.json, summary.json).

    python scripts/analysis/diagnose_tail.py all [seeds=[0,1]] [num=600] [out=/tmp/diag] [policy=<exported policy.pt>]
    python scripts/analysis/diagnose_tail.py run seed=0 num=600 [far_cm=5] [out=/tmp/diag]
    python scripts/analysis/diagnose_tail.py rerun seed=0 [out=/tmp/diag]
    python scripts/analysis/diagnose_tail.py ik seed=0 [payload=0] [controls=30] [out=/tmp/diag]
    python scripts/analysis/diagnose_tail.py prims [seeds=[0,1]] [out=/tmp/diag]
    python scripts/analysis/diagnose_tail.py geoms [seeds=[0,1]] [variants=[original,flange_iso50,...]]
    python scripts/analysis/diagnose_tail.py trace seed=1 index=514 [out=/tmp/diag]
    python scripts/analysis/diagnose_tail.py summary [seeds=[0,1]] [out=/tmp/diag]

CPU only, one process (nice it on shared machines): 600 targets take 2-4 minutes, the IK about
4 s per command (four seeds), the other stages a few minutes for two seeds of 600.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import mujoco
import numpy as np

from wbpose.export import load_policy_metadata
from wbpose.apps.deploy import FALL_TILT_DEG, ObservationBuilder, Robot
from wbpose.targets import angle_between, draw_targets, heading, quat_mul, rotate, rotate_inverse, workspace_file

REPO = Path(__file__).resolve().parents[2]
POLICY = REPO / "policies" / "pose_tracking_alma.pt"
LIMIT_MARGIN = 0.03  # rad: a joint this close to its range counts as at its limit
SAT_SHARE = 0.5  # a drive at its limit for more than this share of the last second counts as saturated
CONTACT_DIST = 0.002  # m: geoms closer than this count as touching (MuJoCo contacts have dist <= 0)

ARM_GEOMS = ("arm_shoulder", "arm_upperarm", "arm_elbow", "arm_forearm", "arm_wrist1", "arm_flange")
KNEE_GEOMS = ("LF_thigh", "RF_thigh", "LH_thigh", "RH_thigh")
ARM_JOINTS = ("SH_ROT", "SH_FLE", "EL_FLE", "FA_ROT", "WRIST_1", "WRIST_2")
FEET = ("LF_foot", "RF_foot", "LH_foot", "RH_foot")


def part_of(name: str) -> str:
    """The body part a geom belongs to, for tables: trunk, thigh, shank, foot, arm link, ground."""
    if name == "base":
        return "trunk"
    if name == "ground":
        return "ground"
    for suffix in ("thigh", "shank", "foot"):
        if name.endswith(suffix):
            return suffix
    return name


# ----------------------------------------------------------------------------- the instrumented harness
class Harness:
    """deploy.py's loop (wbpose.apps.deploy.run) one command at a time, with what the diagnosis needs
    recorded; the integrator is off (the actor alone)."""

    def __init__(self, policy_path: Path = POLICY, mjcf: str | None = None):
        import torch

        self.torch = torch
        self.meta = load_policy_metadata(policy_path, required=True)
        self.policy = torch.jit.load(str(policy_path), map_location="cpu")
        self.policy.eval()
        torch.set_num_threads(1)
        if not mjcf:
            from wbpose.robots import get

            mjcf = str(get(self.meta["robot"]).mjcf)
        self.mjcf = mjcf
        self.robot = Robot(Path(mjcf), self.meta)
        self.build = ObservationBuilder(self.meta)
        m = self.robot.model
        self.decimation = int(round(float(self.meta["control_dt"]) / float(self.meta["sim_dt"])))
        self.control_dt = float(self.meta["control_dt"])
        self.scale = np.asarray(self.meta["action_scale"], float)
        self.q_def = np.asarray(self.meta["default_joint_pos"], float)
        self.window_steps = int(round(float(self.meta["command"].get("reward_window_s", 2.0)) / self.control_dt))
        self.action = np.zeros(len(self.q_def))
        self.names = list(self.meta["joint_names"])
        self.jnt = np.array([m.joint(j).id for j in self.names])
        self.jnt_range = m.jnt_range[self.jnt].copy()
        self.jnt_limited = m.jnt_limited[self.jnt].astype(bool) & (np.abs(self.jnt_range).max(1) < 6.0)
        self.geom_name = [m.geom(i).name for i in range(m.ngeom)]
        self.arm_geoms = {m.geom(g).id for g in ARM_GEOMS}
        self.ground = m.geom("ground").id
        self.fall_geoms = {m.geom(g).id for g in KNEE_GEOMS + ("base",)}
        self.base_body = m.body("base").id
        self.start_pos = np.zeros(3)
        self.frame = np.array([1.0, 0, 0, 0])

    # --- episodes
    def reset_episode(self, first: bool = False) -> None:
        """deploy.run's episode start: back to standing (not before the very first), settle, new frame."""
        r = self.robot
        if not first:
            r.reset()
        self.action = np.zeros(len(self.q_def))
        r.stand(self.q_def, 1.0)  # deploy.py's settle_s
        self.start_pos, start_quat = r.base_pose()
        self.frame = heading(start_quat)

    def to_world(self, pos_h, quat_h):
        return self.start_pos + rotate(self.frame, np.asarray(pos_h, float)), quat_mul(self.frame, np.asarray(quat_h, float))

    def to_heading(self, pos_w):
        return rotate_inverse(self.frame, np.asarray(pos_w, float) - self.start_pos)

    def snapshot(self) -> dict:
        d = self.robot.data
        return {"qpos": d.qpos.tolist(), "qvel": d.qvel.tolist(), "act": d.act.tolist(),
                "ctrl": d.ctrl.tolist(), "action": self.action.tolist(),
                "start_pos": self.start_pos.tolist(), "frame": self.frame.tolist()}

    def restore(self, snap: dict) -> None:
        d = self.robot.data
        d.qpos[:] = snap["qpos"]
        d.qvel[:] = snap["qvel"]
        if d.act.size:
            d.act[:] = snap["act"]
        d.ctrl[:] = snap["ctrl"]
        self.action = np.asarray(snap["action"], float)
        self.start_pos = np.asarray(snap["start_pos"], float)
        self.frame = np.asarray(snap["frame"], float)
        mujoco.mj_forward(self.robot.model, d)

    # --- one command
    def command(self, pos_h, quat_h, hold_s: float = 4.0, detail: bool = True) -> dict:
        """Hold one target ``hold_s`` seconds; the window errors as deploy.py computes them, and (with
        ``detail``) what the diagnosis reads: falls, contacts, drive saturation, joint limits."""
        r, m, d = self.robot, self.robot.model, self.robot.data
        target_pos, target_quat = self.to_world(pos_h, quat_h)
        target_kp = self.build.keypoints_w(target_pos, target_quat)
        hold_steps = int(round(hold_s / self.control_dt))
        last_second = int(round(1.0 / self.control_dt))
        pos_err, rot_err, trace = [], [], []
        fall_contact = None
        sat_count = np.zeros(len(self.names))
        sat_samples = 0
        force_sum = np.zeros(len(self.names))
        contact_steps: dict[tuple[str, str], list[float]] = {}
        for step in range(hold_steps):
            obs = self.build(r, self.action, target_kp)
            with self.torch.no_grad():
                out = self.policy(self.torch.as_tensor(obs, dtype=self.torch.float32)[None])
            self.action = out[0].numpy().astype(float)
            d.ctrl[r.actuators] = self.scale * self.action + self.q_def
            tail = detail and step >= hold_steps - last_second
            for _ in range(self.decimation):
                r.step()
                if tail:  # the force the drive gave against the bound it had in that substep
                    f = d.actuator_force[r.actuators]
                    lo, hi = m.actuator_forcerange[r.actuators].T
                    sat_count += ((hi > 0) & (f >= 0.99 * hi)) | ((lo < 0) & (f <= 0.99 * lo))
                    force_sum += np.abs(f)
                    sat_samples += 1
            ee_pos, ee_quat = r.ee_pose()
            if step >= hold_steps - self.window_steps:
                pos_err.append(float(np.linalg.norm(ee_pos - target_pos)))
                rot_err.append(angle_between(ee_quat, target_quat))
            if (step + 1) % 25 == 0:
                trace.append(round(100 * float(np.linalg.norm(ee_pos - target_pos)), 2))
            if detail:
                for c in d.contact[: d.ncon]:
                    g1, g2 = int(c.geom1), int(c.geom2)
                    if fall_contact is None and c.dist <= 0 and {g1, g2} & {self.ground} and {g1, g2} & self.fall_geoms:
                        fall_contact = (self.geom_name[g1 if g2 == self.ground else g2], round(step * self.control_dt, 2))
                    if tail and c.dist <= CONTACT_DIST and ({g1, g2} & self.arm_geoms):
                        key = tuple(sorted((self.geom_name[g1], self.geom_name[g2])))
                        contact_steps.setdefault(key, []).append(step)
        rec = {"pos_window_cm": 100 * float(np.mean(pos_err)), "rot_window_deg": math.degrees(float(np.mean(rot_err))),
               "pos_final_cm": 100 * pos_err[-1], "trace_cm": trace}
        if not detail:
            return rec
        rec["tilt_deg"] = r.tilt_deg()
        rec["fall_contact"] = fall_contact
        rec["fell"] = bool(rec["tilt_deg"] > FALL_TILT_DEG or fall_contact is not None)
        rec["contacts_end"] = self.contacts_now()
        rec["contacts_last_s"] = {f"{a}|{b}": len(set(s)) / last_second for (a, b), s in contact_steps.items()}
        share = sat_count / max(sat_samples, 1)
        rec["saturation_share"] = dict(zip(self.names, np.round(share, 3).tolist()))
        rec["saturated"] = [n for n, s in zip(self.names, share) if s > SAT_SHARE]
        rec["mean_abs_torque"] = dict(zip(self.names, np.round(force_sum / max(sat_samples, 1), 1).tolist()))
        q = d.qpos[r.joint_qpos]
        lo, hi = self.jnt_range.T
        at = self.jnt_limited & ((q - lo < LIMIT_MARGIN) | (hi - q < LIMIT_MARGIN))
        rec["at_limit"] = [n for n, a in zip(self.names, at) if a]
        ctrl = self.scale * self.action + self.q_def
        beyond = self.jnt_limited & ((ctrl < lo) | (ctrl > hi))
        rec["target_beyond_limit"] = [n for n, b in zip(self.names, beyond) if b]
        rec["ee_end_heading"] = self.to_heading(r.ee_pose()[0]).tolist()
        rec["base_end_heading"] = self.to_heading(d.qpos[0:3]).tolist()
        rec["arm_q_end"] = q[12:].tolist()
        rec["target_kp_w"] = target_kp.tolist()
        return rec

    def contacts_now(self) -> list[dict]:
        """Contacts (and near-contacts) with an arm geom in the present state: pair, distance, normal
        force, where on the trunk (base frame)."""
        m, d = self.robot.model, self.robot.data
        out = []
        f6 = np.zeros(6)
        base_pos, base_mat = d.xpos[self.base_body], d.xmat[self.base_body].reshape(3, 3)
        for i, c in enumerate(d.contact[: d.ncon]):
            g1, g2 = int(c.geom1), int(c.geom2)
            if not ({g1, g2} & self.arm_geoms) or c.dist > CONTACT_DIST:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            arm, other = (g1, g2) if g1 in self.arm_geoms and g2 not in self.arm_geoms else (g2, g1)
            if g1 in self.arm_geoms and g2 in self.arm_geoms:
                arm, other = g1, g2
            out.append({"arm": self.geom_name[arm], "other": self.geom_name[other], "dist_mm": 1000 * float(c.dist),
                        "force_n": float(f6[0]), "pos_base": (base_mat.T @ (c.pos - base_pos)).round(3).tolist()})
        return out


# ----------------------------------------------------------------------------- targets (deploy's sampler, with provenance)
def sample_with_provenance(meta: dict, n: int, seed: int, base_height: float | None = None) -> list[dict]:
    """deploy's targets (wbpose.targets.draw_targets) with the workspace pose's arm angles."""
    with np.load(workspace_file(meta["robot"])) as f:
        pos_b, quat_b, joints = f["pos"].astype(float), f["quat"].astype(float), f["joint_pos"].astype(float)
    out = []
    for t in draw_targets(meta, n, seed, base_height):
        i = t["workspace_index"]
        out.append({"pos_h": t["pos"].tolist(), "quat_h": t["quat"].tolist(), "ws_index": i, "ws_ring": t["ring"],
                    "ws_pos": pos_b[i].tolist(), "ws_joints": joints[i].tolist(),
                    "body_offset": t["body_offset"].tolist(), "body_rpy_deg": np.degrees(t["body_rpy"]).tolist(),
                    "body_quat": quat_mul(t["quat"], quat_b[i] * np.array([1.0, -1.0, -1.0, -1.0])).tolist()})
    return out


# ----------------------------------------------------------------------------- stage: run
def classify(rec: dict) -> str:
    if rec["fell"]:
        return "fell"
    if any(c["other"] != "ground" for c in rec["contacts_end"]):
        return "arm-body contact"
    if rec["saturated"]:
        return "saturated"
    if rec["at_limit"]:
        return "joint limit"
    return "none"


def stage_run(seed: int, num: int, far_cm: float, out: Path, policy: Path = POLICY) -> dict:
    h = Harness(policy)
    h.reset_episode(first=True)  # the standing base's height: deploy's ground check for its targets
    targets = sample_with_provenance(h.meta, num, seed, float(h.robot.base_pose()[0][2]))
    h.robot.reset()
    per_episode = int(round(float(h.meta["command"]["episode_length_s"]) / float(h.meta["command"]["resampling_time_s"])))
    records, t0 = [], time.time()
    prev = None
    for index, t in enumerate(targets):
        place = index % per_episode
        if place == 0:
            h.reset_episode(first=index == 0)
            prev = None
        start = h.snapshot()
        ee0 = h.to_heading(h.robot.ee_pose()[0]).tolist()
        rec = h.command(t["pos_h"], t["quat_h"])
        rec.update({"index": index, "place": place, **t, "ee_start_heading": ee0,
                    "prev_index": None if prev is None else prev["index"],
                    "prev_pos_h": None if prev is None else prev["pos_h"],
                    "prev_quat_h": None if prev is None else prev["quat_h"],
                    "prev_pos_window_cm": None if prev is None else prev["pos_window_cm"],
                    "fell_before": bool(prev is not None and (prev["fell"] or prev.get("fell_before", False)))})
        rec["far"] = rec["pos_window_cm"] > far_cm
        rec["class"] = classify(rec) if rec["far"] else "reached"
        if rec["far"]:
            rec["state_end"] = h.snapshot()
            rec["state_start"] = start
        records.append(rec)
        prev = rec
        if (index + 1) % 50 == 0:
            print(f"  seed {seed}: {index + 1}/{num} targets, {time.time() - t0:.0f} s", flush=True)
    result = {"seed": seed, "num": num, "far_cm": far_cm, "policy": str(policy), "mujoco": mujoco.__version__,
              "episode_targets": per_episode, "records": records}
    path = out / f"run_s{seed}.json"
    path.write_text(json.dumps(result))
    pos = np.array([r["pos_window_cm"] for r in records])
    print(f"seed {seed}: {num} targets, mean {pos.mean():.2f} cm, median {np.median(pos):.2f} cm, "
          f"> {far_cm} cm: {int((pos > far_cm).sum())}, > 20 cm: {int((pos > 20).sum())} -> {path}")
    return result


# ----------------------------------------------------------------------------- stage: rerun
def stage_rerun(seed: int, out: Path, policy: Path = POLICY) -> dict:
    run = json.loads((out / f"run_s{seed}.json").read_text())
    h = Harness(policy)
    rows = []
    for rec in run["records"]:
        # the stuck commands, and the falls (not the commands after a fall: deploy does not end the episode)
        if not rec["far"] or rec["fell_before"]:
            continue
        kind = "fall" if rec["fell"] else "stuck"
        row = {"index": rec["index"], "place": rec["place"], "pos_window_cm": rec["pos_window_cm"], "kind": kind}
        h.reset_episode()
        fresh = h.command(rec["pos_h"], rec["quat_h"])
        row["fresh_cm"], row["fresh_fell"] = fresh["pos_window_cm"], fresh["fell"]
        if rec["prev_pos_h"] is not None:
            h.reset_episode()
            h.command(rec["prev_pos_h"], rec["prev_quat_h"], detail=False)
            again = h.command(rec["pos_h"], rec["quat_h"])
            row["after_prev_only_cm"], row["after_prev_only_fell"] = again["pos_window_cm"], again["fell"]
        if kind == "stuck":
            h.restore(rec["state_end"])
            row["held_4s_more_cm"] = h.command(rec["pos_h"], rec["quat_h"], detail=False)["pos_window_cm"]
        rows.append(row)
        print(f"  {kind} #{rec['index']} place {rec['place']}: {rec['pos_window_cm']:.1f} cm; fresh {row['fresh_cm']:.1f}"
              f"{' (fell)' if row['fresh_fell'] else ''}; after its previous only "
              f"{row.get('after_prev_only_cm', float('nan')):.1f}{' (fell)' if row.get('after_prev_only_fell') else ''}; "
              f"4 s more {row.get('held_4s_more_cm', float('nan')):.1f}", flush=True)
    result = {"seed": seed, "rows": rows}
    (out / f"rerun_s{seed}.json").write_text(json.dumps(result))
    return result


# ----------------------------------------------------------------------------- stage: ik
class WholeBodyIK:
    """Static whole-body reachability of one target on the deployment model (ground added)."""

    def __init__(self, mjcf: str, meta: dict, payload_kg: float = 0.0):
        spec_robot = Robot(Path(mjcf), meta)
        self.m = spec_robot.model
        self.d = mujoco.MjData(self.m)
        m = self.m
        self.meta = meta
        names = list(meta["joint_names"])
        self.qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in names])
        self.dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in names])
        self.arm_dofs = self.dadr[12:]
        self.arm_limit = np.asarray(meta["effort_limit"], float)[12:]
        self.ee_site = m.site(meta.get("ee_site", "ee")).id
        self.feet = np.array([m.site(f).id for f in FEET])
        self.kp_ee = np.asarray(meta["keypoints"]["offsets_ee"], float)
        self.q_def = np.asarray(meta["default_joint_pos"], float)
        ee_body = m.body("dynaarm_WRIST_2").id
        m.body_mass[ee_body] += payload_kg
        self.payload = payload_kg
        # bounds: the MJCF's ranges where it has them; HFE within +-pi; knees kept on their side
        lo, hi = m.jnt_range[[m.joint(j).id for j in names]].T.copy()
        for i, n in enumerate(names):
            if n.endswith("HFE"):
                lo[i], hi[i] = -math.pi, math.pi
            if n.endswith("KFE"):
                sign = np.sign(self.q_def[i])
                lo[i], hi[i] = (0.05, 2.8) if sign > 0 else (-2.8, -0.05)
        self.j_lo, self.j_hi = lo, hi
        # geom pairs that may not touch: every pair the model lets collide with an arm geom in it
        # (arm vs trunk, legs, ground, non-adjacent arm links) and trunk/thigh/shank vs ground
        gid = {m.geom(i).name: i for i in range(m.ngeom)}
        arm = [gid[g] for g in ARM_GEOMS]
        pairs = []
        for a in arm:
            for b in range(m.ngeom):
                if b == a or (b in arm and b < a):
                    continue
                if not (m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a]):
                    continue
                ba, bb = m.geom_bodyid[a], m.geom_bodyid[b]
                if ba == bb or m.body_parentid[ba] == bb or m.body_parentid[bb] == ba:
                    continue
                pairs.append((a, b))
        ground = gid["ground"]
        for g in ["base", *KNEE_GEOMS, "LF_shank", "RF_shank", "LH_shank", "RH_shank"]:
            pairs.append((gid[g], ground))
        self.pairs = pairs
        self.pair_names = [(m.geom(a).name, m.geom(b).name) for a, b in pairs]
        self.clearance = 0.005  # m wanted between geoms (a touch is allowed within 2 mm below it)

    # x = [base pos (3), rotation vector relative to q_ref (3), 18 joints]
    def set_state(self, x: np.ndarray, q_ref: np.ndarray) -> None:
        d = self.d
        d.qpos[0:3] = x[0:3]
        dq = np.empty(4)
        mujoco.mju_axisAngle2Quat(dq, x[3:6] / (np.linalg.norm(x[3:6]) or 1.0), float(np.linalg.norm(x[3:6])))
        q = np.empty(4)
        mujoco.mju_mulQuat(q, q_ref, dq)
        d.qpos[3:7] = q
        d.qpos[self.qadr] = x[6:]
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(self.m, d)
        mujoco.mj_comPos(self.m, d)

    def keypoints(self) -> np.ndarray:
        d = self.d
        R = d.site_xmat[self.ee_site].reshape(3, 3)
        return d.site_xpos[self.ee_site] + self.kp_ee @ R.T

    def distances(self) -> np.ndarray:
        return np.array([mujoco.mj_geomDistance(self.m, self.d, a, b, 0.05, None) for a, b in self.pairs])

    def arm_torque(self) -> np.ndarray:
        tau = np.zeros(self.m.nv)
        mujoco.mj_rne(self.m, self.d, 0, tau)  # qvel = qacc = 0: gravity (with the payload) only
        return tau[self.arm_dofs]

    def com_outside(self, hull_eq: np.ndarray) -> float:
        c = self.d.subtree_com[self.m.body("base").id]
        return float(np.max(hull_eq[:, :2] @ c[:2] + hull_eq[:, 2]))

    def residual(self, x, q_ref, target_kp, feet_ref, hull_eq):
        self.set_state(x, q_ref)
        r_kp = (self.keypoints() - target_kp).ravel()
        r_feet = 3.0 * (self.d.site_xpos[self.feet] - feet_ref).ravel()
        r_pen = 10.0 * np.maximum(0.0, self.clearance - self.distances())
        r_tau = 0.01 * np.maximum(0.0, np.abs(self.arm_torque()) - 0.95 * self.arm_limit)
        r_com = np.array([3.0 * max(0.0, self.com_outside(hull_eq) + 0.02)])
        r_reg = 1e-3 * (x[6:] - self.q_def)
        return np.concatenate([r_kp, r_feet, r_pen, r_tau, r_com, r_reg])

    def check(self, x, q_ref, target_kp, feet_ref, hull_eq, target_pos, target_quat) -> dict:
        self.set_state(x, q_ref)
        ee_pos = self.d.site_xpos[self.ee_site].copy()
        ee_quat = np.empty(4)
        mujoco.mju_mat2Quat(ee_quat, self.d.site_xmat[self.ee_site])
        dist = self.distances()
        tau = self.arm_torque()
        worst = int(np.argmin(dist))
        rep = {"pos_cm": 100 * float(np.linalg.norm(ee_pos - target_pos)),
               "rot_deg": math.degrees(angle_between(ee_quat, target_quat)),
               "feet_cm": 100 * float(np.abs(self.d.site_xpos[self.feet] - feet_ref).max()),
               "min_dist_mm": 1000 * float(dist[worst]), "closest_pair": "|".join(self.pair_names[worst]),
               "torque_ratio": float(np.max(np.abs(tau) / self.arm_limit)),
               "torque_joint": ARM_JOINTS[int(np.argmax(np.abs(tau) / self.arm_limit))],
               "com_outside_cm": 100 * self.com_outside(hull_eq),
               "base_height": float(self.d.qpos[2]), "joints": self.d.qpos[self.qadr].round(3).tolist(),
               "base_quat": self.d.qpos[3:7].round(4).tolist()}
        fails = []
        if rep["pos_cm"] > 1.0 or rep["rot_deg"] > 3.0:
            fails.append("pose")
        if rep["feet_cm"] > 1.0:
            fails.append("feet")
        if rep["min_dist_mm"] < -2.0:
            fails.append("collision")
        if rep["torque_ratio"] > 1.0:
            fails.append("torque")
        if rep["com_outside_cm"] > 0.0:
            fails.append("com")
        rep["fails"] = fails
        rep["ok"] = not fails
        return rep

    def solve(self, seeds: dict[str, np.ndarray], q_ref, target_pos, target_quat, feet_ref) -> dict:
        from scipy.optimize import least_squares
        from scipy.spatial import ConvexHull

        target_kp = np.stack([target_pos + rotate(target_quat, k) for k in self.kp_ee])
        hull_eq = ConvexHull(feet_ref[:, :2]).equations  # a.x + b.y + c <= 0 inside
        lo = np.r_[[-np.inf] * 3, [-math.pi] * 3, self.j_lo]
        hi = np.r_[[np.inf] * 3, [math.pi] * 3, self.j_hi]
        results = {}
        for name, x0 in seeds.items():
            x0 = np.clip(np.asarray(x0, float), lo + 1e-6, hi - 1e-6)
            sol = least_squares(self.residual, x0, bounds=(lo, hi), args=(q_ref, target_kp, feet_ref, hull_eq),
                                diff_step=1e-5, max_nfev=150, xtol=1e-10, ftol=1e-10, gtol=1e-10)
            rep = self.check(sol.x, q_ref, target_kp, feet_ref, hull_eq, target_pos, target_quat)
            rep["cost"] = float(sol.cost)
            results[name] = rep
        return results

    def seed_from_state(self, qpos, q_ref) -> np.ndarray:
        """The unknowns for a full qpos, rotation taken relative to q_ref."""
        qpos = np.asarray(qpos, float)
        dq = np.empty(4)
        mujoco.mju_mulQuat(dq, np.array([q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]]), qpos[3:7])
        if dq[0] < 0:
            dq = -dq
        v = np.zeros(3)
        mujoco.mju_quat2Vel(v, dq, 1.0)
        return np.r_[qpos[0:3], v, qpos[self.qadr]]


def stage_ik(seed: int, out: Path, payload: float, controls: int, policy: Path = POLICY) -> dict:
    run = json.loads((out / f"run_s{seed}.json").read_text())
    fresh_end = {}
    meta = load_policy_metadata(policy, required=True)
    from wbpose.robots import get

    mjcf = str(get(meta["robot"]).mjcf)
    h = Harness(policy)
    ik = WholeBodyIK(mjcf, meta, payload)
    home = h.robot.model.key("home").qpos.copy()
    recs = [r for r in run["records"] if r["far"] and not r["fell"]]
    rng = np.random.default_rng(1)
    reached = [r for r in run["records"] if not r["far"] and not r["fell"]]
    control = [reached[i] for i in sorted(rng.choice(len(reached), size=min(controls, len(reached)), replace=False))]
    rows = []
    t0 = time.time()
    for kind, group in (("stuck", recs), ("control", control)):
        for rec in group:
            # the state the command ended in (stuck ones saved theirs; a control is run again to its end)
            if "state_end" in rec:
                state = rec["state_end"]
            else:
                state = replay_to_end(h, run, rec)
            qpos = np.asarray(state["qpos"], float)
            h.restore(state)
            feet_ref = h.robot.data.site_xpos[[h.robot.model.site(f).id for f in FEET]].copy()
            q_ref = qpos[3:7].copy()
            target_pos, target_quat = h.to_world(rec["pos_h"], rec["quat_h"])
            seeds = {"stuck": ik.seed_from_state(qpos, q_ref)}
            stand = home.copy()
            stand[0:3] = np.r_[qpos[0:2], home[2]]
            stand[3:7] = heading(qpos[3:7])
            seeds["q_def"] = ik.seed_from_state(stand, q_ref)
            # the workspace pose's arm angles on a base moved by the sampled body transform
            ws = stand.copy()
            ws[0:3] = h.start_pos + rotate(h.frame, np.asarray(rec["body_offset"]))
            ws[3:7] = quat_mul(h.frame, np.asarray(rec["body_quat"]))
            ws[ik.qadr[12:]] = rec["ws_joints"]
            seeds["workspace"] = ik.seed_from_state(ws, q_ref)
            if kind == "stuck":
                fe = fresh_run_end(h, rec)
                if fe is not None:
                    seeds["fresh_run"] = ik.seed_from_state(fe["qpos"], q_ref)
                    fresh_end[rec["index"]] = fe["pos_window_cm"]
            res = ik.solve(seeds, q_ref, target_pos, target_quat, feet_ref)
            ok = [n for n, r in res.items() if r["ok"]]
            best = min(res, key=lambda n: (not res[n]["ok"], res[n]["cost"]))
            rows.append({"index": rec["index"], "kind": kind, "pos_window_cm": rec["pos_window_cm"],
                         "reachable": bool(ok), "ok_seeds": ok, "best_seed": best, "best": res[best],
                         "seeds": {n: {k: r[k] for k in ("pos_cm", "rot_deg", "feet_cm", "min_dist_mm", "closest_pair",
                                                         "torque_ratio", "torque_joint", "com_outside_cm", "fails", "joints")}
                                   for n, r in res.items()},
                         "fresh_run_cm": fresh_end.get(rec["index"]),
                         "stuck_joints": qpos[ik.qadr].round(3).tolist()})
            b = res[best]
            print(f"  {kind} #{rec['index']} ({rec['pos_window_cm']:.1f} cm): {'reachable' if ok else 'NOT reachable'} "
                  f"[{','.join(ok) or best + ': ' + ','.join(b['fails'])}] pos {b['pos_cm']:.2f} cm rot {b['rot_deg']:.1f} "
                  f"feet {b['feet_cm']:.2f} min dist {b['min_dist_mm']:.1f} mm ({b['closest_pair']}) "
                  f"torque {b['torque_ratio']:.2f} ({b['torque_joint']}) - {time.time() - t0:.0f} s", flush=True)
    result = {"seed": seed, "payload_kg": payload, "rows": rows}
    (out / f"ik_s{seed}{'' if payload == 0 else f'_m{payload:g}'}.json").write_text(json.dumps(result))
    return result


def replay_to_end(h: Harness, run: dict, rec: dict) -> dict:
    """Run the episode of ``rec`` again up to its end (deterministic) and return the state."""
    first = rec["index"] - rec["place"]
    h.reset_episode()
    for r in run["records"][first: rec["index"] + 1]:
        h.command(r["pos_h"], r["quat_h"], detail=False)
    return h.snapshot()


def fresh_run_end(h: Harness, rec: dict) -> dict | None:
    h.reset_episode()
    res = h.command(rec["pos_h"], rec["quat_h"], detail=False)
    snap = h.snapshot()
    snap["pos_window_cm"] = res["pos_window_cm"]
    return snap


# ----------------------------------------------------------------------------- stage: prims
# The real robot's collision bodies, from the public URDFs (radius, length in m). ANYmal D:
# leggedrobotics/anymal_d_simple_description urdf/anymal.urdf; DynaArm:
# Duatic/dynaarm_description dynaarm_parameters.urdf.xacro (link01..link05 collision cylinders).
REAL_PRIMS = {
    "base": "box 0.894 x 0.1615 x 0.256 at z +0.016, plus 4 HAA-drive cylinders r 0.089 x 0.148 at (+-0.235, +-0.081, 0) "
            "and a lidar cylinder r 0.07 at (-0.31, 0, 0.16)",
    "thigh": "HFE drive cylinder r 0.054 x 0.119; thigh: end cylinders r 0.07 x 0.083 + box 0.093 x 0.063 x 0.285",
    "shank": "KFE drive cylinder r 0.054; knee cylinder r 0.071 x 0.057 + box 0.133 x 0.083 x 0.057; shank tube r 0.0175 x 0.396",
    "arm_shoulder": "link01 (shoulder): cylinder r 0.05 x 0.24, across the arm (along the SH_FLE axis)",
    "arm_upperarm": "link02 (upper arm): cylinder r 0.05 x 0.40",
    "arm_elbow": "link03 (elbow + forearm): one cylinder r 0.047 x 0.46",
    "arm_forearm": "link03 (elbow + forearm): one cylinder r 0.047 x 0.46 (link04 has none)",
    "arm_wrist1": "link05 (wrist): cylinder r 0.055 x 0.18",
    "arm_flange": "none (link06)",
}
REAL_RADIUS = {"arm_shoulder": 0.05, "arm_upperarm": 0.05, "arm_elbow": 0.047, "arm_forearm": 0.047,
               "arm_wrist1": 0.055, "thigh": 0.07, "shank": 0.071}


def model_prims(mjcf: str) -> list[dict]:
    m = mujoco.MjModel.from_xml_path(mjcf)
    out = []
    for i in range(m.ngeom):
        name = m.geom(i).name
        t = int(m.geom_type[i])
        size = m.geom_size[i]
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            desc = f"capsule r {size[0]:.4f}, segment {2 * size[1]:.3f} (overall {2 * size[1] + 2 * size[0]:.3f})"
            radius = float(size[0])
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            desc = f"box {2 * size[0]:.3f} x {2 * size[1]:.4f} x {2 * size[2]:.3f} at z {m.geom_pos[i][2]:+.3f}"
            radius = None
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            desc = f"cylinder r {size[0]:.3f} x {2 * size[1]:.3f}"
            radius = float(size[0])
        else:
            desc = f"sphere r {size[0]:.4f}"
            radius = float(size[0])
        out.append({"geom": name, "model": desc, "radius": radius, "part": part_of(name)})
    return out


def stage_prims(seeds: list[int], out: Path) -> dict:
    from wbpose.robots import get

    meta = load_policy_metadata(POLICY, required=True)
    mjcf = str(get(meta["robot"]).mjcf)
    prims = model_prims(mjcf)
    m = mujoco.MjModel.from_xml_path(mjcf)
    assert np.allclose(m.geom("base").size, TRUNK_HALF) and np.allclose(m.geom("base").pos, TRUNK_CENTRE), \
        "the trunk box changed: update TRUNK_HALF / TRUNK_CENTRE"
    involve: dict[str, int] = {}
    far_not_fell = 0
    for s in seeds:
        path = out / f"run_s{s}.json"
        if not path.exists():
            continue
        for r in json.loads(path.read_text())["records"]:
            if not r["far"] or r["fell"]:
                continue
            far_not_fell += 1
            seen = set()
            for c in r["contacts_end"]:
                if c["other"] == "ground":
                    continue
                seen |= {c["arm"], c["other"]}
            for g in seen:
                involve[g] = involve.get(g, 0) + 1
    rows = []
    for p in prims:
        key = p["geom"] if p["geom"] in REAL_PRIMS else p["part"]
        real = REAL_PRIMS.get(key, "")
        rr = REAL_RADIUS.get(key)
        ratio = None if (rr is None or p["radius"] is None) else p["radius"] / rr
        rows.append({**p, "real": real, "radius_ratio_model_over_real": ratio, "stuck_touching": involve.get(p["geom"], 0)})
    result = {"stuck_commands": far_not_fell, "rows": rows}
    (out / "prims.json").write_text(json.dumps(result, indent=1))
    print(f"{'geom':<14}{'model':<62}{'r/real':>7}{'stuck':>7}")
    for r in rows:
        ratio = "" if r["radius_ratio_model_over_real"] is None else f"{r['radius_ratio_model_over_real']:.2f}"
        print(f"{r['geom']:<14}{r['model']:<62}{ratio:>7}{r['stuck_touching']:>7}")
    return result


# ----------------------------------------------------------------------------- stage: geoms (counterfactual primitives)
def _variant_original(spec) -> None:
    pass


def _variant_flange_iso50(spec) -> None:
    """The flange as an ISO 9409-1-50 tool flange (63 mm across) instead of 80 mm."""
    spec.geom("arm_flange").size[0] = 0.0315


def _variant_arm_minus_1cm(spec) -> None:
    """Every arm primitive 1 cm thinner in radius."""
    for g in ARM_GEOMS:
        spec.geom(g).size[0] -= 0.01


def _variant_urdf_trunk(spec) -> None:
    """The trunk as ANYmal D's URDF has it: the longer box, 16 mm higher, and the four HAA drives."""
    base = spec.geom("base")
    base.size[:3] = [0.447, 0.08075, 0.128]
    base.pos = [0.0, 0.0, 0.016]
    body = spec.body("base")
    for sx in (1, -1):
        for sy in (1, -1):
            g = body.add_geom()
            g.name = f"haa_drive_{'F' if sx > 0 else 'H'}{'L' if sy > 0 else 'R'}"
            g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
            g.size[0] = 0.089
            g.fromto = [sx * 0.2353 - 0.0741, sy * 0.08075, 0.0, sx * 0.2353 + 0.0741, sy * 0.08075, 0.0]
            g.contype, g.conaffinity = 2, 9
            g.mass = 0.0


VARIANTS = {"original": _variant_original, "flange_iso50": _variant_flange_iso50,
            "arm_minus_1cm": _variant_arm_minus_1cm, "urdf_trunk": _variant_urdf_trunk}


def variant_mjcf(name: str, out: Path) -> str:
    from wbpose.robots import get

    spec = mujoco.MjSpec.from_file(str(get("alma").mjcf))
    VARIANTS[name](spec)
    path = out / f"alma_{name}.xml"
    path.write_text(spec.to_xml())
    return str(path)


def stage_geoms(seeds: list[int], out: Path, variants: list[str], policy: Path = POLICY) -> dict:
    """The stuck commands again, each in its own episode from the reset, on models whose primitives differ."""
    result = {}
    for v in variants:
        h = Harness(policy, mjcf=variant_mjcf(v, out))
        rows = []
        for s in seeds:
            run = json.loads((out / f"run_s{s}.json").read_text())
            for rec in run["records"]:
                if not rec["far"] or rec["fell"]:
                    continue
                first = rec["index"] - rec["place"]
                h.reset_episode()
                for r in run["records"][first: rec["index"]]:
                    h.command(r["pos_h"], r["quat_h"], detail=False)
                again = h.command(rec["pos_h"], rec["quat_h"])
                rows.append({"seed": s, "index": rec["index"], "class": rec["class"], "pos_window_cm": rec["pos_window_cm"],
                             "variant_cm": again["pos_window_cm"], "variant_class": classify(again) if again["pos_window_cm"] > 5 else "reached",
                             "variant_fell": again["fell"]})
        n = len(rows)
        by = {}
        for r in rows:
            k = r["class"]
            by.setdefault(k, [0, 0])
            by[k][0] += 1
            by[k][1] += int(r["variant_cm"] < 2.0)
        result[v] = {"n": n, "reached_2cm": sum(r["variant_cm"] < 2.0 for r in rows),
                     "still_far": sum(r["variant_cm"] > 5.0 for r in rows),
                     "mean_cm_before": float(np.mean([r["pos_window_cm"] for r in rows])),
                     "mean_cm_variant": float(np.mean([r["variant_cm"] for r in rows])),
                     "reached_by_class": {k: f"{b}/{a}" for k, (a, b) in by.items()}, "rows": rows}
        print(f"{v}: of {n} stuck commands {result[v]['reached_2cm']} reach (< 2 cm), {result[v]['still_far']} stay > 5 cm; "
              f"mean {result[v]['mean_cm_before']:.1f} -> {result[v]['mean_cm_variant']:.1f} cm; reached by class "
              f"{result[v]['reached_by_class']}", flush=True)
    (out / "geoms.json").write_text(json.dumps(result))
    return result


# ----------------------------------------------------------------------------- stage: trace (one command, step by step)
def stage_trace(seed: int, index: int, out: Path, every: int = 5, policy: Path = POLICY) -> list[dict]:
    """Replay one command's episode and print, every ``every`` control steps of that command, the base's
    tilt and height, the EE error, the arm joints, the drives at their limits and the contacts."""
    run = json.loads((out / f"run_s{seed}.json").read_text())
    rec = run["records"][index]
    h = Harness(policy)
    h.reset_episode()
    for r in run["records"][index - rec["place"]: index]:
        h.command(r["pos_h"], r["quat_h"], detail=False)
    r, m, d = h.robot, h.robot.model, h.robot.data
    target_pos, target_quat = h.to_world(rec["pos_h"], rec["quat_h"])
    target_kp = h.build.keypoints_w(target_pos, target_quat)
    rows = []
    print(f"seed {seed} #{index} (place {rec['place']}): target {np.round(rec['pos_h'], 2)}, previous "
          f"{None if rec['prev_pos_h'] is None else np.round(rec['prev_pos_h'], 2)}; window error {rec['pos_window_cm']:.1f} cm")
    print(f"{'t':>5}{'tilt':>6}{'z':>6}{'err cm':>8}  arm q (SH_ROT..WRIST_2)                  at limit / contacts")
    for step in range(int(round(4.0 / h.control_dt))):
        obs = h.build(r, h.action, target_kp)
        with h.torch.no_grad():
            h.action = h.policy(h.torch.as_tensor(obs, dtype=h.torch.float32)[None])[0].numpy().astype(float)
        d.ctrl[r.actuators] = h.scale * h.action + h.q_def
        sat = np.zeros(len(h.names), bool)
        for _ in range(h.decimation):
            r.step()
            f = d.actuator_force[r.actuators]
            lo, hi = m.actuator_forcerange[r.actuators].T
            sat |= ((hi > 0) & (f >= 0.99 * hi)) | ((lo < 0) & (f <= 0.99 * lo))
        if step % every:
            continue
        ee = r.ee_pose()[0]
        cons = sorted({f"{h.geom_name[c.geom1]}|{h.geom_name[c.geom2]}" for c in d.contact[: d.ncon]
                       if c.dist <= 0 and not ({h.geom_name[c.geom1], h.geom_name[c.geom2]} & set(FEET))})
        row = {"t": round((step + 1) * h.control_dt, 2), "tilt_deg": round(r.tilt_deg(), 1), "base_z": round(float(d.qpos[2]), 3),
               "err_cm": round(100 * float(np.linalg.norm(ee - target_pos)), 1),
               "arm_q": np.round(d.qpos[r.joint_qpos][12:], 2).tolist(),
               "saturated": [n for n, s_ in zip(h.names, sat) if s_], "contacts": cons}
        rows.append(row)
        print(f"{row['t']:>5.2f}{row['tilt_deg']:>6.0f}{row['base_z']:>6.2f}{row['err_cm']:>8.1f}  "
              f"{str(row['arm_q']):<42}{','.join(row['saturated'])} {' '.join(cons)}")
    (out / f"trace_s{seed}_{index}.json").write_text(json.dumps({"record": {k: v for k, v in rec.items() if k not in
                                                                          ("state_end", "state_start")}, "rows": rows}))
    return rows


# ----------------------------------------------------------------------------- stage: summary
TRUNK_CENTRE = np.zeros(3)
TRUNK_HALF = np.array([0.40, 0.0808, 0.128])  # the MJCF's 'base' box (checked in stage_prims)


def _where(p) -> dict:
    x, y, z = p
    return {"front": x > 0.25, "low": z < 0.0, "left": y > 0.0, "planar": math.hypot(x, y)}


def stage_summary(seeds: list[int], out: Path) -> dict:
    recs, reruns, iks, fall_reruns = [], [], [], []
    far_cm = 5.0
    for s in seeds:
        p = out / f"run_s{s}.json"
        if p.exists():
            run = json.loads(p.read_text())
            far_cm = run["far_cm"]
            recs += [{**r, "seed": s} for r in run["records"]]
        p = out / f"rerun_s{s}.json"
        if p.exists():
            rows = json.loads(p.read_text())["rows"]
            reruns += [{**r, "seed": s} for r in rows if r.get("kind", "stuck") == "stuck"]
            fall_reruns += [{**r, "seed": s} for r in rows if r.get("kind") == "fall"]
        p = out / f"ik_s{s}.json"
        if p.exists():
            iks += [{**r, "seed": s} for r in json.loads(p.read_text())["rows"]]
    if not recs:
        raise SystemExit(f"no run_s*.json in {out}")
    S: dict = {}
    pos = np.array([r["pos_window_cm"] for r in recs])
    far = [r for r in recs if r["far"]]
    total_err = pos.sum()
    S["targets"] = len(recs)
    S["mean_cm"], S["median_cm"] = float(pos.mean()), float(np.median(pos))
    S["far"] = len(far)
    S["over_20cm"] = int((pos > 20).sum())
    S["far_share_of_error"] = float(sum(r["pos_window_cm"] for r in far) / total_err)
    S["mean_without_far_cm"] = float(pos[pos <= far_cm].mean())
    print(f"{len(recs)} targets (seeds {seeds}): mean {pos.mean():.2f} cm, median {np.median(pos):.2f}; "
          f"> {far_cm} cm: {len(far)} ({100 * len(far) / len(recs):.1f} %), > 20 cm: {S['over_20cm']} "
          f"({100 * S['over_20cm'] / len(recs):.1f} %); the far ones carry {100 * S['far_share_of_error']:.0f} % of the "
          f"summed error; mean without them {S['mean_without_far_cm']:.2f} cm")
    # classes
    classes: dict[str, list] = {}
    for r in far:
        classes.setdefault(r["class"], []).append(r)
    S["classes"] = {}
    print(f"\n{'class':<18}{'n':>4}{'share':>8}{'err share':>10}{'mean cm':>9}")
    for c in ("fell", "arm-body contact", "saturated", "joint limit", "none"):
        g = classes.get(c, [])
        e = sum(r["pos_window_cm"] for r in g)
        S["classes"][c] = {"n": len(g), "share_of_far": len(g) / max(len(far), 1),
                           "share_of_far_error": e / max(sum(r["pos_window_cm"] for r in far), 1e-9),
                           "mean_cm": e / max(len(g), 1)}
        print(f"{c:<18}{len(g):>4}{100 * len(g) / max(len(far), 1):>7.0f}%{100 * S['classes'][c]['share_of_far_error']:>9.0f}%"
              f"{e / max(len(g), 1):>9.1f}")
    stuck = [r for r in far if not r["fell"]]
    # flags crossed (not fallen)
    flag = {"contact": lambda r: any(c["other"] != "ground" for c in r["contacts_end"]),
            "arm sat.": lambda r: any(j in ARM_JOINTS for j in r["saturated"]),
            "leg sat.": lambda r: any(j not in ARM_JOINTS for j in r["saturated"]),
            "limit": lambda r: bool(r["at_limit"])}
    S["flags_stuck"] = {k: sum(bool(f(r)) for r in stuck) for k, f in flag.items()}
    print(f"\nstuck (far, not fallen): {len(stuck)}; flags: " + ", ".join(f"{k} {v}" for k, v in S["flags_stuck"].items()))
    pair_count: dict[str, int] = {}
    pair_force: dict[str, list] = {}
    for r in stuck:
        seen = {}
        for c in r["contacts_end"]:
            if c["other"] == "ground":
                continue
            k = f"{c['arm']} - {c['other']}"
            seen[k] = seen.get(k, 0.0) + c["force_n"]
        for k, f in seen.items():
            pair_count[k] = pair_count.get(k, 0) + 1
            pair_force.setdefault(k, []).append(f)
    S["pairs"] = {k: {"n": v, "median_force_n": float(np.median(pair_force[k]))} for k, v in
                  sorted(pair_count.items(), key=lambda kv: -kv[1])}
    print("contact pairs at the end of stuck commands (commands, median normal force):")
    for k, v in S["pairs"].items():
        print(f"  {k:<32}{v['n']:>4}  {v['median_force_n']:.0f} N")
    sat: dict[str, int] = {}
    for r in stuck:
        for j in r["saturated"]:
            sat[j] = sat.get(j, 0) + 1
    S["saturated_drives"] = dict(sorted(sat.items(), key=lambda kv: -kv[1]))
    print("saturated drives (> 50 % of the last second) in stuck commands: " +
          ", ".join(f"{k} {v}" for k, v in S["saturated_drives"].items()))
    lim: dict[str, int] = {}
    for r in stuck:
        for j in r["at_limit"]:
            lim[j] = lim.get(j, 0) + 1
    S["joints_at_limit"] = lim
    print("joints at a limit in stuck commands: " + ", ".join(f"{k} {v}" for k, v in lim.items()))
    # where the contact is on the trunk
    faces: dict[str, int] = {}
    for r in stuck:
        for c in r["contacts_end"]:
            if c["other"] != "base":
                continue
            x, y, z = c["pos_base"]
            face = ("front" if x > 0.38 else "rear" if x < -0.38 else "top" if z > 0.11 else "bottom" if z < -0.11
                    else "side")
            faces[face] = faces.get(face, 0) + 1
            break
    S["trunk_faces"] = faces
    print("where on the trunk: " + ", ".join(f"{k} {v}" for k, v in faces.items()))
    # within the classes: the arm drives saturated, the wrist at its stop, the 'none' ones still moving
    sub = {}
    for c in ("arm-body contact", "joint limit", "none"):
        g = classes.get(c, [])
        sub[c] = {"n": len(g), "arm_drive_saturated": sum(any(j in ARM_JOINTS for j in r["saturated"]) for r in g),
                  "shoulder_saturated": sum(bool({"SH_ROT", "SH_FLE"} & set(r["saturated"])) for r in g),
                  "wrist1_at_stop": sum("WRIST_1" in r["at_limit"] for r in g),
                  "still_converging": sum(r["trace_cm"][-1] < 0.7 * r["trace_cm"][3] for r in g),
                  "rot_over_90deg": sum(r["rot_window_deg"] > 90 for r in g),
                  "median_rot_deg": float(np.median([r["rot_window_deg"] for r in g])) if g else float("nan")}
    S["within_classes"] = sub
    for c, v in sub.items():
        print(f"  {c}: " + ", ".join(f"{k} {v[k]:.0f}" if isinstance(v[k], float) else f"{k} {v[k]}" for k in v))
    S["mean_contribution_cm"] = {c: sum(r["pos_window_cm"] for r in classes.get(c, [])) / len(recs)
                                 for c in ("fell", "arm-body contact", "saturated", "joint limit", "none")}
    S["mean_contribution_cm"]["within 5 cm"] = float(pos[pos <= far_cm].sum() / len(recs))
    print("contribution to the mean (cm): " + ", ".join(f"{k} {v:.2f}" for k, v in S["mean_contribution_cm"].items()))
    # the causes, first match wins, by their share of the far commands' summed error
    start_z = np.mean([r["state_start"]["start_pos"][2] for r in far])  # standing height after the settle

    def cause(r):
        if r["fell"]:
            return "fall (after a fall in the episode)" if r["fell_before"] else "fall"
        if r["pos_h"][2] < -start_z:
            return "target below the ground"
        if any(c["other"] != "ground" for c in r["contacts_end"]):
            return "arm jammed on the body"
        if "WRIST_1" in r["at_limit"]:
            return "wrist (WRIST_1) at its stop"
        if r["at_limit"]:
            return "other joint at a limit"
        if r["trace_cm"][-1] < 0.7 * r["trace_cm"][3]:
            return "still converging"
        if r["rot_window_deg"] > 90:
            return "another arm configuration (rot > 90 deg)"
        return "stalled, no flag"

    far_err = sum(r["pos_window_cm"] for r in far)
    causes: dict[str, list] = {}
    for r in far:
        causes.setdefault(cause(r), []).append(r["pos_window_cm"])
    S["causes"] = {k: {"n": len(v), "share_of_tail_error": sum(v) / far_err, "mean_cm": float(np.mean(v))}
                   for k, v in sorted(causes.items(), key=lambda kv: -sum(kv[1]))}
    print("causes by share of the far commands' summed error:")
    for k, v in S["causes"].items():
        print(f"  {k:<42}{v['n']:>4}{100 * v['share_of_tail_error']:>6.0f} %{v['mean_cm']:>8.1f} cm")
    # place in episode, rings
    S["by_place"] = {}
    for pl in range(3):
        g = [r for r in recs if r["place"] == pl]
        n_st = sum(r["far"] and not r["fell"] for r in g)
        S["by_place"][pl] = {"n": len(g), "stuck": n_st, "fell": sum(r["far"] and r["fell"] for r in g)}
    print("by place in episode: " + "; ".join(f"{pl}: {v['stuck']} stuck + {v['fell']} fell of {v['n']}"
                                                for pl, v in S["by_place"].items()))
    S["by_ring"] = {}
    for ring in range(5):
        g = [r for r in recs if r["ws_ring"] == ring]
        S["by_ring"][ring] = {"n": len(g), "stuck": sum(r["far"] and not r["fell"] for r in g)}
    print("by workspace ring (a ring uniformly, then a pose in it, as training draws): " +
          "; ".join(f"{k}: {v['stuck']}/{v['n']}" for k, v in S["by_ring"].items()))
    # target positions and previous targets
    def share(rows, key):
        v = [_where(r[key])for r in rows if r[key] is not None]
        return {k: float(np.mean([w[k] for w in v])) if v else float("nan") for k in ("front", "low", "left")}, len(v)

    later = [r for r in recs if r["place"] > 0]
    later_stuck = [r for r in stuck if r["place"] > 0]
    S["prev_all"], n_all = share(later, "prev_pos_h")
    S["prev_stuck"], n_st = share(later_stuck, "prev_pos_h")
    S["target_all"], _ = share(recs, "pos_h")
    S["target_stuck"], _ = share(stuck, "pos_h")

    def step_len(r):
        return float(np.linalg.norm(np.subtract(r["pos_h"], r["prev_pos_h"])))

    S["step_all_m"] = float(np.median([step_len(r) for r in later]))
    S["step_stuck_m"] = float(np.median([step_len(r) for r in later_stuck])) if later_stuck else float("nan")
    print("\nprevious target (heading frame; front: x > 0.25 m, the shoulder; low: z < 0, the base origin):")
    print(f"  all later commands ({n_all}): " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in S["prev_all"].items()) +
          f"; median step {S['step_all_m']:.2f} m")
    print(f"  stuck later commands ({n_st}): " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in S["prev_stuck"].items()) +
          f"; median step {S['step_stuck_m']:.2f} m")
    print("target itself: all " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in S["target_all"].items()) +
          "; stuck " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in S["target_stuck"].items()))
    # cross tabs: stuck / commands by a key of (previous target, target)
    def cross_tab(name: str, title: str, key) -> None:
        tab: dict[str, list[int]] = {}
        for r in later:
            counts = tab.setdefault(key(r["prev_pos_h"], r["pos_h"]), [0, 0])
            counts[0] += 1
            counts[1] += int(r["far"] and not r["fell"])
        S[name] = tab
        print(f"stuck / commands by {title}: " + "; ".join(f"{k}: {v[1]}/{v[0]}" for k, v in tab.items()))

    cross_tab("prev_target_tab", "(previous, target) front/rear",
              lambda p, t: f"{'prev front' if p[0] > 0.25 else 'prev rear'} -> {'target front' if t[0] > 0.25 else 'target rear'}")
    cross_tab("prev_target_tab_low", "(previous, target) low/high",
              lambda p, t: f"{'prev low' if p[2] < 0 else 'prev high'} -> {'target low' if t[2] < 0 else 'target high'}")
    # side switch: target on the other side (y sign) from the previous, crossing over the trunk
    cross_tab("side_switch_tab", "left-right switch",
              lambda p, t: "side switch" if np.sign(t[1]) != np.sign(p[1]) else "same side")
    # the target against the trunk (the box as the robot stood at the episode's start, heading frame)
    # and whether the straight way from the EE's start to the target goes through it
    centre, half = TRUNK_CENTRE, TRUNK_HALF

    def box_dist(p):
        q = np.abs(np.asarray(p) - centre) - half
        return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))

    def crosses(a, b, pad=0.05):
        a, b = np.asarray(a), np.asarray(b)
        return any(box_dist(a + t * (b - a)) < pad for t in np.linspace(0.05, 0.95, 40))

    geo = {}
    for name, rows in (("all", recs), ("stuck", stuck)):
        dist = np.array([box_dist(r["pos_h"]) for r in rows])
        geo[name] = {"inside_box": float(np.mean(dist < 0)), "within_10cm": float(np.mean(dist < 0.10)),
                     "below_base_origin": float(np.mean([r["pos_h"][2] < 0 for r in rows])),
                     "below_trunk": float(np.mean([r["pos_h"][2] < -half[2] for r in rows])),
                     "path_through_trunk": float(np.mean([crosses(r["ee_start_heading"], r["pos_h"]) for r in rows]))}
    S["target_geometry"] = geo
    for name, g in geo.items():
        print(f"targets ({name}): inside the trunk box {100 * g['inside_box']:.0f} %, within 10 cm of it "
              f"{100 * g['within_10cm']:.0f} %, below the base origin {100 * g['below_base_origin']:.0f} %, below the trunk "
              f"{100 * g['below_trunk']:.0f} %, straight path from the EE through the trunk {100 * g['path_through_trunk']:.0f} %")
    # rates: how likely a command is stuck given its straight path crosses the trunk
    cr = [crosses(r["ee_start_heading"], r["pos_h"]) for r in recs]
    st_flag = [r["far"] and not r["fell"] for r in recs]
    S["stuck_rate_path_through"] = float(np.mean([s for s, c in zip(st_flag, cr) if c]))
    S["stuck_rate_path_clear"] = float(np.mean([s for s, c in zip(st_flag, cr) if not c]))
    print(f"stuck rate: straight path through the trunk {100 * S['stuck_rate_path_through']:.1f} % "
          f"({sum(cr)} commands), clear {100 * S['stuck_rate_path_clear']:.1f} %")
    # stalled, not slow: the error at 2 s against the end
    slow = [r for r in stuck if r["trace_cm"][3] > 0 and r["trace_cm"][-1] < 0.7 * r["trace_cm"][3]]
    S["stuck_still_converging"] = len(slow)
    print(f"stuck commands still converging (error at 4 s < 0.7 x at 2 s): {len(slow)} of {len(stuck)}")
    # reruns
    if reruns:
        n = len(reruns)
        fresh_ok = sum(r["fresh_cm"] < 2.0 for r in reruns)
        fresh_far = sum(r["fresh_cm"] > 5.0 for r in reruns)
        prev_rows = [r for r in reruns if "after_prev_only_cm" in r]
        prev_far = sum(r["after_prev_only_cm"] > 5.0 for r in prev_rows)
        more_ok = sum(r["held_4s_more_cm"] < 2.0 for r in reruns)
        S["rerun"] = {"n": n, "fresh_reached_2cm": fresh_ok, "fresh_far_5cm": fresh_far,
                      "prev_only_n": len(prev_rows), "prev_only_far": prev_far, "held_more_reached_2cm": more_ok,
                      "place0_stuck": sum(r["place"] == 0 for r in reruns)}
        print(f"\nrerun of {n} stuck commands: from a standing reset {fresh_ok} reached (< 2 cm), {fresh_far} still > 5 cm; "
              f"after only their previous target (from standing) {prev_far}/{len(prev_rows)} stuck again; "
              f"held 4 s longer {more_ok} reach (< 2 cm)")
        by_class: dict[str, list] = {}
        cls = {(r["seed"], r["index"]): r["class"] for r in recs}
        for r in reruns:
            by_class.setdefault(cls[(r["seed"], r["index"])], []).append(r["fresh_cm"] < 2.0)
        S["rerun"]["fresh_reached_by_class"] = {k: f"{sum(v)}/{len(v)}" for k, v in by_class.items()}
        by_place: dict[int, list] = {}
        for r in reruns:
            by_place.setdefault(r["place"], []).append(r["fresh_cm"] < 2.0)
        S["rerun"]["fresh_reached_by_place"] = {k: f"{sum(v)}/{len(v)}" for k, v in sorted(by_place.items())}
        print(f"  reached from standing, by class: {S['rerun']['fresh_reached_by_class']}; by place: "
              f"{S['rerun']['fresh_reached_by_place']}")
        # the previous targets of the commands that a standing start cures, against the rest
        key = {(r["seed"], r["index"]): r for r in recs}
        cured = [key[(r["seed"], r["index"])] for r in reruns if r["fresh_cm"] < 2.0 and r["place"] > 0]
        kept = [key[(r["seed"], r["index"])] for r in reruns if r["fresh_cm"] >= 2.0 and r["place"] > 0]
        for name, rows in (("cured_by_standing_start", cured), ("not_cured", kept)):
            if not rows:
                continue
            w = [_where(r["prev_pos_h"]) for r in rows]
            S["rerun"][name] = {"n": len(rows), **{k: float(np.mean([x[k] for x in w])) for k in ("front", "low", "left")},
                                "median_step_m": float(np.median([step_len(r) for r in rows])),
                                "side_switch": float(np.mean([np.sign(r["pos_h"][1]) != np.sign(r["prev_pos_h"][1]) for r in rows])),
                                "prev_path_through_trunk": float(np.mean([crosses(r["ee_start_heading"], r["pos_h"]) for r in rows]))}
            v = S["rerun"][name]
            print(f"  {name} ({v['n']}): previous target front {100 * v['front']:.0f} %, low {100 * v['low']:.0f} %, left "
                  f"{100 * v['left']:.0f} %, median step {v['median_step_m']:.2f} m, side switch {100 * v['side_switch']:.0f} %, "
                  f"this command's straight path from the EE's start through the trunk {100 * v['prev_path_through_trunk']:.0f} %")
        S["rerun_error_share_recovered"] = float(
            sum(r["pos_window_cm"] for r in reruns if r["fresh_cm"] < 2.0) / max(sum(r["pos_window_cm"] for r in reruns), 1e-9))
    if fall_reruns:
        n = len(fall_reruns)
        S["fall_rerun"] = {"n": n, "place0": sum(r["place"] == 0 for r in fall_reruns),
                           "fresh_fell": sum(r["fresh_fell"] for r in fall_reruns),
                           "fresh_reached_2cm": sum(r["fresh_cm"] < 2.0 and not r["fresh_fell"] for r in fall_reruns),
                           "prev_only_n": sum("after_prev_only_cm" in r for r in fall_reruns),
                           "prev_only_fell": sum(bool(r.get("after_prev_only_fell")) for r in fall_reruns)}
        print(f"falls: {n} (first commands {S['fall_rerun']['place0']}); from a standing reset "
              f"{S['fall_rerun']['fresh_fell']} fall again, {S['fall_rerun']['fresh_reached_2cm']} reach < 2 cm; after only "
              f"their previous target {S['fall_rerun']['prev_only_fell']}/{S['fall_rerun']['prev_only_n']} fall again")
    if iks:
        st = [r for r in iks if r["kind"] == "stuck"]
        co = [r for r in iks if r["kind"] == "control"]
        S["ik"] = {"stuck": len(st), "stuck_reachable": sum(r["reachable"] for r in st),
                   "control": len(co), "control_reachable": sum(r["reachable"] for r in co)}
        fails: dict[str, int] = {}
        for r in st:
            if not r["reachable"]:
                for f in r["best"]["fails"]:
                    fails[f] = fails.get(f, 0) + 1
        S["ik"]["unreachable_reasons"] = fails
        seeds_ok: dict[str, int] = {}
        for r in st:
            for n in r["ok_seeds"]:
                seeds_ok[n] = seeds_ok.get(n, 0) + 1
        S["ik"]["ok_by_seed"] = seeds_ok
        err_reach = sum(r["pos_window_cm"] for r in st if r["reachable"])
        S["ik"]["reachable_error_share"] = err_reach / max(sum(r["pos_window_cm"] for r in st), 1e-9)
        # how far the nearest valid configuration (solved from the stuck state) is from the stuck one
        moves = []
        for r in st:
            sol = r["seeds"].get("stuck")
            if r["reachable"] and sol and not sol["fails"]:
                moves.append(np.abs(np.subtract(sol["joints"][12:], r["stuck_joints"][12:])))
        if moves:
            moves = np.array(moves)
            S["ik"]["arm_move_from_stuck_rad_median"] = dict(zip(ARM_JOINTS, np.median(moves, 0).round(2).tolist()))
            S["ik"]["arm_move_from_stuck_max_over_0p5"] = int((moves.max(1) > 0.5).sum())
            S["ik"]["arm_move_n"] = len(moves)
            print("IK solution from the stuck state, median arm-joint change (rad): " +
                  ", ".join(f"{k} {v}" for k, v in S["ik"]["arm_move_from_stuck_rad_median"].items()) +
                  f"; {S['ik']['arm_move_from_stuck_max_over_0p5']} of {len(moves)} need a joint to move > 0.5 rad")
        print(f"\nIK: stuck {S['ik']['stuck_reachable']}/{len(st)} reachable (their error share "
              f"{100 * S['ik']['reachable_error_share']:.0f} %); control (reached) {S['ik']['control_reachable']}/{len(co)}; "
              f"unreachable because: {fails}; seeds that solved: {seeds_ok}")
    (out / "summary.json").write_text(json.dumps(S, indent=1))
    return S


# ----------------------------------------------------------------------------- main
STAGES = ("run", "rerun", "ik", "prims", "geoms", "trace", "summary", "all")
DEFAULTS = {"index": 0, "variants": list(VARIANTS), "seed": 0, "seeds": [], "num": 600, "far_cm": 5.0,
            "payload": 0.0, "controls": 30, "out": "/tmp/diag", "policy": str(POLICY)}
"""policy: the exported policy (policy.pt, its policy.json beside it) the stages run; index: trace's
command (its index in run_s<seed>.json); variants: the models geoms runs the stuck commands on;
seeds: several seeds at once (else seed); num: targets per seed; payload: EE payload (kg) for the
IK's torque check; controls: reached commands the IK solves as a control of the solver."""


def main(argv: list[str]) -> int:
    from wbpose.cli import parse_overrides, resolve
    from wbpose.errors import ConfigError, closest

    if not argv or argv[0] not in STAGES:
        got = argv[0] if argv else "nothing"
        raise ConfigError(f"first argument: a stage, one of {', '.join(STAGES)} (got {got!r}"
                          f"{closest(got, STAGES) if argv else ''})")
    stage, a = argv[0], resolve(parse_overrides(argv[1:]), DEFAULTS)
    unknown = sorted(set(a["variants"]) - set(VARIANTS))
    if unknown:
        raise ConfigError(f"variants: unknown {unknown}; choose from {', '.join(VARIANTS)}")
    policy = Path(a["policy"])
    if not policy.is_file():
        raise ConfigError(f"policy: no file {policy}")
    out = Path(a["out"])
    out.mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in a["seeds"]] or [a["seed"]]
    if stage in ("run", "all"):
        for s in seeds:
            stage_run(s, a["num"], a["far_cm"], out, policy)
    if stage in ("rerun", "all"):
        for s in seeds:
            stage_rerun(s, out, policy)
    if stage in ("ik", "all"):
        for s in seeds:
            stage_ik(s, out, a["payload"], a["controls"], policy)
    if stage in ("prims", "all"):
        stage_prims(seeds, out)
    if stage == "trace":
        stage_trace(a["seed"], a["index"], out, policy=policy)
    if stage in ("geoms", "all"):
        stage_geoms(seeds, out, a["variants"], policy)
    if stage in ("summary", "all"):
        stage_summary(seeds, out)
    return 0


if __name__ == "__main__":
    import sys

    from wbpose.cli import run

    sys.exit(run(main))
