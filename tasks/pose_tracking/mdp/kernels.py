"""The keypoint command's per-world work as Warp kernels: one launch each instead of
dozens (resp. hundreds) of small torch kernels per step.

``command_update``: per step, the keypoints, their distances and the progress, position and
orientation errors, the reward window's sums, and the metrics of commands that end.

``resample_targets``: target resampling: draw, transform, check the ground, pick, write the
target, its keypoints, the EE's keypoints and their distances.

A step resamples the worlds whose command ended or that were reset, a few per step. Written
with torch ops, drawing ``max_tries`` candidates for every world costs ~240 small kernels per
step whatever the mask holds (the GPU profile in docs/benchmarks.md: the largest share of the
env's own time). Here each world is one thread: it draws its candidates one by one, stops at
the first that clears the ground, and writes its target, so a resample is one launch.

Per candidate, exactly the rule of ``KeypointPoseCommand`` (tasks/pose_tracking/mdp/commands.py):
a non-empty workspace ring uniformly, a pose of that ring uniformly (``WorkspaceSampler``), a
body transform (x, y, z, roll, pitch, yaw uniform in their ranges, R = Rz Ry Rx) applied as
``T_delta * pose``, then the heading frame of the episode's start; kept when its z is at least
``min_height`` above the coarse height map at its xy (nearest grid point, 0 outside the grid),
else the next; after ``tries`` misses the q_def EE pose in the same heading frame, counted.
With ``replay_p`` > 0, in training only, a world first draws with that probability one of the
replay buffer's poses (targets of earlier commands that ended far off, stored in the heading
frame of their episode's start) and takes it if it clears the ground; no draw at all otherwise,
so that evaluation's random streams do not depend on it.
Quaternions are (w, x, y, z) in the arrays, Warp's (x, y, z, w) inside the kernel.
"""

from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def _quat(a: wp.array2d(dtype=wp.float32), i: int) -> wp.quat:
    return wp.quat(a[i, 1], a[i, 2], a[i, 3], a[i, 0])


@wp.func
def _vec(a: wp.array2d(dtype=wp.float32), i: int) -> wp.vec3:
    return wp.vec3(a[i, 0], a[i, 1], a[i, 2])


@wp.func
def heading_of(q: wp.quat) -> wp.quat:
    """Rotation about world z by q's yaw."""
    yaw = wp.atan2(2.0 * (q[3] * q[2] + q[0] * q[1]), 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
    return wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)


@wp.func
def ground_height(hmap: wp.array2d(dtype=wp.float32), has_map: int, origin: wp.vec2, spacing: float,
                  x: float, y: float) -> float:
    """The height map's nearest grid point (round half up, as HeightMap.query); 0 outside."""
    if has_map == 0:
        return 0.0
    ix = int(wp.floor((x - origin[0]) / spacing + 0.5))
    iy = int(wp.floor((y - origin[1]) / spacing + 0.5))
    if ix < 0 or iy < 0 or ix >= hmap.shape[0] or iy >= hmap.shape[1]:
        return 0.0
    return hmap[ix, iy]


@wp.kernel
def seed_states(seed: int, states: wp.array(dtype=wp.uint32)):
    i = wp.tid()
    states[i] = wp.rand_init(seed, i)


@wp.kernel
def resample_targets(
    mask: wp.array(dtype=wp.bool),
    states: wp.array(dtype=wp.uint32),
    ws_pos: wp.array2d(dtype=wp.float32),
    ws_quat: wp.array2d(dtype=wp.float32),
    bin_start: wp.array(dtype=wp.int32),
    bin_count: wp.array(dtype=wp.int32),
    nonempty: wp.array(dtype=wp.int32),
    offset_lo: wp.array(dtype=wp.float32),
    offset_span: wp.array(dtype=wp.float32),
    base_pos: wp.array2d(dtype=wp.float32),
    base_quat: wp.array2d(dtype=wp.float32),
    fallback_pos: wp.vec3,
    fallback_quat: wp.quat,
    hmap: wp.array2d(dtype=wp.float32),
    has_map: int,
    origin: wp.vec2,
    spacing: float,
    min_height: float,
    tries: int,
    keypoints: wp.array2d(dtype=wp.float32),
    ee_pos: wp.array2d(dtype=wp.float32),
    ee_quat: wp.array2d(dtype=wp.float32),
    out_pos: wp.array2d(dtype=wp.float32),
    out_quat: wp.array2d(dtype=wp.float32),
    out_keypoints: wp.array3d(dtype=wp.float32),
    keypoints_w: wp.array3d(dtype=wp.float32),
    keypoint_dist: wp.array2d(dtype=wp.float32),
    best_dist: wp.array2d(dtype=wp.float32),
    fallbacks: wp.array(dtype=wp.int32),
    replay_p: float,
    training: wp.array(dtype=wp.bool),
    replay_pos: wp.array2d(dtype=wp.float32),
    replay_quat: wp.array2d(dtype=wp.float32),
    replay_count: wp.array(dtype=wp.int64),
    replayed: wp.array(dtype=wp.int32),
    far_p: float,
    far_k: int,
    far_drawn: wp.array(dtype=wp.int32),
):
    i = wp.tid()
    if not mask[i]:
        return
    state = states[i]
    start = _vec(base_pos, i)
    heading = heading_of(_quat(base_quat, i))
    pos = start + wp.quat_rotate(heading, fallback_pos)
    quat = heading * fallback_quat
    found = int(0)
    if replay_p > 0.0 and training[0]:
        # a hard command again: one of the replay buffer's poses (heading frame), if it clears the ground
        stored = int(wp.min(replay_count[0], wp.int64(replay_pos.shape[0])))
        if stored > 0 and wp.randf(state) < replay_p:
            k = wp.randi(state, 0, stored)
            cand_pos = start + wp.quat_rotate(heading, _vec(replay_pos, k))
            if cand_pos[2] >= ground_height(hmap, has_map, origin, spacing, cand_pos[0], cand_pos[1]) + min_height:
                pos = cand_pos
                quat = wp.normalize(heading * _quat(replay_quat, k))
                found = 1
                wp.atomic_add(replayed, 0, 1)
    # a distant target (training only, with probability far_p): the farthest from the EE of far_k
    # candidates that clear the ground. Off (far_p 0) it draws no random number, so the stream of
    # targets is the one without it
    far = int(0)
    if far_p > 0.0 and training[0] and found == 0:
        if wp.randf(state) < far_p:
            far = 1
            wp.atomic_add(far_drawn, 0, 1)
    ee_now = _vec(ee_pos, i)
    farthest = float(-1.0)
    valid = int(0)
    draws = tries
    if far == 1:
        draws = tries * far_k
    for _t in range(draws):
        if found == 0 or (far == 1 and valid < far_k):
            ring = nonempty[wp.randi(state, 0, nonempty.shape[0])]
            k = bin_start[ring] + wp.randi(state, 0, bin_count[ring])
            u0 = offset_lo[0] + offset_span[0] * wp.randf(state)
            u1 = offset_lo[1] + offset_span[1] * wp.randf(state)
            u2 = offset_lo[2] + offset_span[2] * wp.randf(state)
            roll = offset_lo[3] + offset_span[3] * wp.randf(state)
            pitch = offset_lo[4] + offset_span[4] * wp.randf(state)
            yaw = offset_lo[5] + offset_span[5] * wp.randf(state)
            q_delta = (wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), yaw)
                       * wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), pitch)
                       * wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), roll))
            rel_pos = wp.vec3(u0, u1, u2) + wp.quat_rotate(q_delta, _vec(ws_pos, k))
            cand_pos = start + wp.quat_rotate(heading, rel_pos)
            if cand_pos[2] >= ground_height(hmap, has_map, origin, spacing, cand_pos[0], cand_pos[1]) + min_height:
                valid += 1
                d = wp.length(cand_pos - ee_now)
                if far == 0 or d > farthest:
                    farthest = d
                    pos = cand_pos
                    quat = wp.normalize(heading * (q_delta * _quat(ws_quat, k)))
                found = 1
    if found == 0:
        wp.atomic_add(fallbacks, 0, 1)
    states[i] = state
    for c in range(3):
        out_pos[i, c] = pos[c]
    out_quat[i, 0] = quat[3]
    out_quat[i, 1] = quat[0]
    out_quat[i, 2] = quat[1]
    out_quat[i, 3] = quat[2]
    # the new command's keypoints, the EE's (this world's state may have been reset), and the
    # distances the progress reward starts from
    ep = _vec(ee_pos, i)
    eq = _quat(ee_quat, i)
    for j in range(keypoints.shape[0]):
        p = pos + wp.quat_rotate(quat, _vec(keypoints, j))
        cur = ep + wp.quat_rotate(eq, _vec(keypoints, j))
        for c in range(3):
            out_keypoints[i, j, c] = p[c]
            keypoints_w[i, j, c] = cur[c]
        d = wp.length(p - cur)
        keypoint_dist[i, j] = d
        best_dist[i, j] = d


@wp.kernel
def command_update(
    dt: float,
    window_start: float,
    command_end: float,
    ee_pos: wp.array2d(dtype=wp.float32),
    ee_quat: wp.array2d(dtype=wp.float32),
    target_pos: wp.array2d(dtype=wp.float32),
    target_quat: wp.array2d(dtype=wp.float32),
    target_keypoints: wp.array3d(dtype=wp.float32),
    keypoints_ee: wp.array2d(dtype=wp.float32),
    time_in_command: wp.array(dtype=wp.float32),
    keypoints_w: wp.array3d(dtype=wp.float32),
    keypoint_dist: wp.array2d(dtype=wp.float32),
    best_dist: wp.array2d(dtype=wp.float32),
    progress: wp.array(dtype=wp.float32),
    pos_error: wp.array(dtype=wp.float32),
    rot_error: wp.array(dtype=wp.float32),
    in_window: wp.array(dtype=wp.bool),
    ended: wp.array(dtype=wp.bool),
    win_sums: wp.array2d(dtype=wp.float32),
    last: wp.array2d(dtype=wp.float32),
    has_completed: wp.array(dtype=wp.bool),
    just_completed: wp.array(dtype=wp.bool),
    episode_sums: wp.array2d(dtype=wp.float32),
):
    """One world's command bookkeeping for one step (KeypointPoseCommand.update).

    win_sums: (window position sum, window orientation sum, window steps); last: (window
    position mean, window orientation mean, final position, final orientation) of the last
    completed command; episode_sums: (position means, orientation means, commands) of the episode.
    """
    i = wp.tid()
    t = time_in_command[i] + dt
    time_in_command[i] = t
    p = _vec(ee_pos, i)
    q = _quat(ee_quat, i)
    gain = float(0.0)
    for k in range(keypoints_ee.shape[0]):
        kp = p + wp.quat_rotate(q, _vec(keypoints_ee, k))
        d = wp.length(wp.vec3(target_keypoints[i, k, 0], target_keypoints[i, k, 1], target_keypoints[i, k, 2]) - kp)
        for c in range(3):
            keypoints_w[i, k, c] = kp[c]
        keypoint_dist[i, k] = d
        best = best_dist[i, k]
        if d < best:
            gain += best - d
            best_dist[i, k] = d
    progress[i] = gain / 3.0
    pe = wp.length(p - _vec(target_pos, i))
    dq = q * wp.quat_inverse(_quat(target_quat, i))
    re = 2.0 * wp.atan2(wp.length(wp.vec3(dq[0], dq[1], dq[2])), wp.abs(dq[3]))
    pos_error[i] = pe
    rot_error[i] = re
    eps = 1e-4
    w = t > window_start + eps
    in_window[i] = w
    if w:
        win_sums[i, 0] += pe
        win_sums[i, 1] += re
        win_sums[i, 2] += 1.0
    done = t >= command_end - eps
    ended[i] = done
    just_completed[i] = done
    if done:
        n = wp.max(win_sums[i, 2], 1.0)
        last[i, 0] = win_sums[i, 0] / n
        last[i, 1] = win_sums[i, 1] / n
        last[i, 2] = pe
        last[i, 3] = re
        has_completed[i] = True
        episode_sums[i, 0] += last[i, 0]
        episode_sums[i, 1] += last[i, 1]
        episode_sums[i, 2] += 1.0
