#!/usr/bin/env python3
"""Sim-to-sim check of a legged-rl policy in MuJoCo.

Reads a policy card (``policy.json``, version 1) and its ONNX network, rebuilds the robot from
the card's URDF in MuJoCo (free-floating base, flat floor, collision geometry only, no self-
collision), drives the actuated joints with the same explicit PD law as legged-rl
(``tau = clip(kp (q* - q) - kd qd, +-tau_max)`` recomputed at every physics step and applied as
a generalized force through ``data.qfrc_applied``), and runs the walk task's 45-command
evaluation sweep. Writes an ``eval.json`` with the fields of the Rust one and, with
``--compare``, a rapier-vs-MuJoCo table (``sim2sim.md`` beside the output).

Units and frames, as in legged-rl: SI units (m, s, rad, N, N·m); world z up; the base frame is
the URDF root link's frame; velocities in observations and errors are base-frame velocities of
the base frame's origin. Quaternions are MuJoCo's (w, x, y, z).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import xml.etree.ElementTree as ET

import numpy as np

SWEEP_VX = (-1.0, -0.5, 0.0, 0.5, 1.0)
SWEEP_VY = (-0.5, 0.0, 0.5)
SWEEP_YAW = (-1.0, 0.0, 1.0)
SOLVED_LIN, SOLVED_YAW = 0.25, 0.35  # a command is "solved" below both errors, without a fall
MAX_SPEED, MAX_PENETRATION = 100.0, 0.2  # legged-rl's blow-up limits (SimConfig defaults)
SPAWN_CLEARANCE = 0.01  # legged-rl spawns the feet 1 cm above the ground (LeggedCore::spawn_height)
G = 9.81


class CardError(Exception):
    """A problem with the card, the URDF or the ONNX file, reported without a traceback."""


def sweep_commands():
    """The evaluation sweep, vx outer, then vy, then yaw (the order of `sweep_commands` in Rust)."""
    return [[vx, vy, yaw] for vx in SWEEP_VX for vy in SWEEP_VY for yaw in SWEEP_YAW]


# --------------------------------------------------------------------------------------------
# The policy card
# --------------------------------------------------------------------------------------------

_MISSING = object()


def field(d, path, kind, length=None, optional=False, default=None):
    """Reads `path` ("a.b.c") from the card dict `d`, checking its type: kind is one of
    "num", "int", "str", "bool", "dict", "list", "nums" (list of numbers). Errors name the field."""
    cur = d
    for part in path.split("."):
        if not isinstance(cur, dict) or part not in cur:
            if optional:
                return default
            raise CardError(f"card field `{path}` is missing")
        cur = cur[part]
    if cur is None and optional:
        return default
    is_num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    ok = {
        "num": is_num(cur),
        "int": isinstance(cur, int) and not isinstance(cur, bool),
        "str": isinstance(cur, str),
        "bool": isinstance(cur, bool),
        "dict": isinstance(cur, dict),
        "list": isinstance(cur, list),
        "nums": isinstance(cur, list) and all(is_num(x) for x in cur),
    }[kind]
    if not ok:
        what = {"num": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
                "dict": "an object", "list": "a list", "nums": "a list of numbers"}[kind]
        raise CardError(f"card field `{path}`: expected {what}, got {json.dumps(cur)[:80]}")
    if length is not None and len(cur) != length:
        raise CardError(f"card field `{path}`: expected {length} values, got {len(cur)}")
    return cur


def load_card(path):
    """Parses and checks a policy card. Returns a plain dict of checked values (numpy arrays for
    per-joint vectors); paths are made absolute against the card's folder."""
    try:
        with open(path) as f:
            raw = json.load(f)
    except OSError as e:
        raise CardError(f"cannot read the card {path}: {e.strerror}")
    except json.JSONDecodeError as e:
        raise CardError(f"the card {path} is not JSON: {e}")
    if not isinstance(raw, dict):
        raise CardError(f"the card {path} is not a JSON object")
    version = field(raw, "version", "int")
    if version != 1:
        raise CardError(f"card field `version`: this checker reads version 1, got {version}")
    if raw.get("robot") is None:
        raise CardError(f"task `{raw.get('task')}` has no robot (card field `robot` is null): "
                        "sim-to-sim needs a legged robot task")
    here = os.path.dirname(os.path.abspath(path))
    rel = lambda p: p if os.path.isabs(p) else os.path.join(here, p)
    c = {"task": field(raw, "task", "str"), "onnx": rel(field(raw, "onnx", "str"))}
    names = field(raw, "robot.joint_names", "list")
    if not names or not all(isinstance(n, str) for n in names):
        raise CardError("card field `robot.joint_names`: expected a non-empty list of strings")
    nj = len(names)
    c["joint_names"] = names
    c["urdf"] = rel(field(raw, "robot.urdf", "str"))
    for k in ("default_joint_pos", "kp", "kd", "torque_limits"):
        c[k] = np.array(field(raw, f"robot.{k}", "nums", nj), dtype=np.float64)
    if np.any(c["torque_limits"] < 0):
        raise CardError("card field `robot.torque_limits`: must be >= 0")
    c["mass"] = float(field(raw, "robot.mass", "num"))
    c["spawn_height"] = float(field(raw, "robot.spawn_height", "num"))
    c["sim_dt"] = float(field(raw, "control.sim_dt", "num"))
    c["decimation"] = field(raw, "control.decimation", "int")
    c["policy_dt"] = float(field(raw, "control.policy_dt", "num"))
    if c["sim_dt"] <= 0 or c["decimation"] < 1:
        raise CardError("card fields `control.sim_dt` > 0 and `control.decimation` >= 1 are required")
    if abs(c["policy_dt"] - c["sim_dt"] * c["decimation"]) > 1e-6:
        raise CardError(f"card field `control.policy_dt` ({c['policy_dt']}) differs from "
                        f"sim_dt·decimation ({c['sim_dt'] * c['decimation']})")
    c["friction"] = float(field(raw, "sim.friction", "num"))
    c["contact_threshold"] = float(field(raw, "sim.contact_threshold", "num"))
    c["length_s"] = float(field(raw, "episode.length_s", "num"))
    c["act_dim"] = field(raw, "action.dim", "int")
    c["act_clip"] = float(field(raw, "action.clip", "num"))
    c["act_scale"] = float(field(raw, "action.scale", "num"))
    kind = field(raw, "action.kind", "str")
    if kind != "joint_position_offset":
        raise CardError(f"card field `action.kind`: only `joint_position_offset` is supported, got `{kind}`")
    if c["act_dim"] != nj:
        raise CardError(f"card field `action.dim` ({c['act_dim']}) differs from the "
                        f"{nj} joints of `robot.joint_names`")
    c["io"] = {k: field(raw, f"io.{k}", "str") for k in ("obs", "actions")}
    for k in ("state_in", "state_out"):
        c["io"][k] = field(raw, f"io.{k}", "str", optional=True)
    c["io"]["state_dim"] = field(raw, "io.state_dim", "int", optional=True, default=0)
    if (c["io"]["state_in"] is None) != (c["io"]["state_out"] is None):
        raise CardError("card fields `io.state_in` and `io.state_out` must both be set or both null")
    if c["io"]["state_in"] is not None and c["io"]["state_dim"] < 1:
        raise CardError("card field `io.state_dim` must be >= 1 when `io.state_in` is set")
    c["obs_dim"] = field(raw, "observation.dim", "int")
    c["obs_clip"] = float(field(raw, "observation.clip", "num"))
    c["terms"] = parse_terms(field(raw, "observation.terms", "list"), c["obs_dim"], nj)
    return c


# supported terms → their length ("nj": one per joint, "k*nj": K actions of nj values)
_TERM_LEN = {"base_lin_vel": 3, "base_ang_vel": 3, "projected_gravity": 3, "velocity_commands": 3,
             "joint_pos_rel": "nj", "joint_vel": "nj", "last_action": "k*nj"}


def parse_terms(terms, dim, nj):
    """Checks the observation terms: known names with the right lengths, scale/offset per
    component (a number is broadcast; offset defaults to 0), and that the non-empty terms tile
    [0, dim) without gaps or overlaps. Returns [(name, start, len, scale, offset)]."""
    out, covered = [], np.zeros(dim, dtype=int)
    for i, t in enumerate(terms):
        p = f"observation.terms[{i}]"
        if not isinstance(t, dict):
            raise CardError(f"card field `{p}`: expected an object")
        name = t.get("name")
        if not isinstance(name, str):
            raise CardError(f"card field `{p}.name`: expected a string")
        for k in ("start", "len"):
            if not isinstance(t.get(k), int) or isinstance(t.get(k), bool) or t[k] < 0:
                raise CardError(f"card field `{p}.{k}` ({name}): expected an integer >= 0")
        start, n = t["start"], t["len"]
        if n == 0:
            continue
        want = _TERM_LEN.get(name)
        if want is None:
            raise CardError(f"observation term `{name}` ({p}) is not supported by the MuJoCo "
                            "checker (it knows " + ", ".join(_TERM_LEN) + ")")
        if want == "nj" and n != nj or isinstance(want, int) and n != want:
            raise CardError(f"card field `{p}.len`: term `{name}` has {want if want != 'nj' else nj} values, card says {n}")
        if want == "k*nj" and n % nj:
            raise CardError(f"card field `{p}.len`: term `last_action` must be a multiple of {nj}, got {n}")
        vecs = []
        for k, dflt in (("scale", None), ("offset", 0.0)):
            v = t.get(k, dflt)
            if v is None:
                raise CardError(f"card field `{p}.{k}` ({name}) is missing")
            try:
                v = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                raise CardError(f"card field `{p}.{k}` ({name}): expected numbers") from None
            v = np.broadcast_to(v, (n,)) if v.ndim == 0 else v
            if v.shape != (n,):
                raise CardError(f"card field `{p}.{k}` ({name}): expected {n} values, got {v.size}")
            vecs.append(v)
        if start + n > dim:
            raise CardError(f"card field `{p}`: term `{name}` [{start}, {start + n}) exceeds observation.dim {dim}")
        covered[start:start + n] += 1
        out.append((name, start, n, vecs[0], vecs[1]))
    if np.any(covered != 1):
        bad = np.flatnonzero(covered != 1)
        raise CardError(f"card field `observation.terms`: entries {bad[:8].tolist()} of the {dim}-value "
                        "observation are covered by no term or by several")
    return out


# --------------------------------------------------------------------------------------------
# The MuJoCo model
# --------------------------------------------------------------------------------------------

def prepare_urdf(path):
    """URDF text for MuJoCo: <visual> and robot-level <material> elements removed (only
    collision geometry is simulated) and collision mesh files resolved to absolute paths
    (`package://NAME/rest` against the URDF's folder and its ancestors, relative paths against
    the URDF's folder)."""
    try:
        tree = ET.parse(path)
    except (OSError, ET.ParseError) as e:
        raise CardError(f"cannot read the URDF {path} (card field `robot.urdf`): {e}")
    root, here = tree.getroot(), os.path.dirname(os.path.abspath(path))
    for parent in root.iter():
        for child in list(parent):
            if child.tag == "visual" or (parent is root and child.tag == "material"):
                parent.remove(child)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename", "")
        if fn.startswith("package://"):
            pkg, _, rest = fn[len("package://"):].partition("/")
            cands, d = [], here
            while True:  # <ancestor>/<pkg>/<rest>, or the URDF folder is the package itself
                cands += [os.path.join(d, pkg, rest), os.path.join(d, rest)]
                if os.path.dirname(d) == d:
                    break
                d = os.path.dirname(d)
        else:
            cands = [fn if os.path.isabs(fn) else os.path.join(here, fn)]
        found = next((c for c in cands if os.path.isfile(c)), None)
        if found is None:
            raise CardError(f"collision mesh `{fn}` of {path} not found (tried {cands[0]})")
        mesh.set("filename", found)
    return ET.tostring(root, encoding="unicode")


def build_model(card, armature=0.0, cone="elliptic", impratio=100.0, integrator="euler"):
    """Compiles the robot: the URDF root link gets a free joint; every collision geom collides
    with the floor only (robot geoms contype 1 / conaffinity 0, floor 0 / 1), condim 3, sliding
    friction = card sim.friction on both sides (MuJoCo combines by max, so the pair gets exactly
    sim.friction); joint damping and friction loss 0, armature `armature`; physics step
    card control.sim_dt; friction cone `cone` with `impratio` (the default elliptic / 100 is
    MuJoCo Menagerie's Go2 setting: with MuJoCo's plain pyramidal / 1 the soft friction lets
    stance feet creep, 0.25 rad of hip splay in 5 s of standing). Returns (model, info dict)."""
    import mujoco
    try:
        spec = mujoco.MjSpec.from_string(prepare_urdf(card["urdf"]))
    except Exception as e:  # MuJoCo's parser errors are ValueErrors with a message
        raise CardError(f"MuJoCo cannot parse the URDF {card['urdf']}: {e}")
    roots = spec.worldbody.bodies
    if len(roots) != 1 or roots[0].joints:
        raise CardError(f"the URDF {card['urdf']} must have one free root link (found {len(roots)} roots)")
    root = roots[0]
    root.add_freejoint()  # the first joint of the tree: qpos[0:7] = (x, y, z, qw, qx, qy, qz), qvel[0:6]
    mu = card["friction"]
    for j in spec.joints:
        j.armature, j.frictionloss = armature, 0.0
        j.damping = np.zeros(np.shape(j.damping)) if np.ndim(j.damping) else 0.0  # a 3-vector in MuJoCo 4
    for g in spec.geoms:
        g.contype, g.conaffinity, g.condim = 1, 0, 3
        g.friction = [mu, 0.005, 0.0001]  # torsional/rolling unused at condim 3
        g.margin = g.gap = 0.0
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                            contype=0, conaffinity=1, condim=3, friction=[mu, 0.005, 0.0001])
    spec.option.timestep = card["sim_dt"]
    spec.option.cone = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[cone]
    spec.option.impratio = impratio
    spec.option.integrator = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                              "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
                              "rk4": mujoco.mjtIntegrator.mjINT_RK4}[integrator]
    try:
        model = spec.compile()
    except Exception as e:
        raise CardError(f"MuJoCo cannot compile the robot of {card['urdf']}: {e}")
    root_id = model.body(root.name).id
    model_joints = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] != mujoco.mjtJoint.mjJNT_FREE]
    missing = [n for n in card["joint_names"] if n not in model_joints]
    if missing:
        raise CardError(f"card field `robot.joint_names`: {missing} not in the URDF (it has {model_joints})")
    passive = [n for n in model_joints if n not in card["joint_names"]]
    jid = [model.joint(n).id for n in card["joint_names"]]
    info = {
        "root_id": root_id,
        "qadr": model.jnt_qposadr[jid].copy(), "dadr": model.jnt_dofadr[jid].copy(),
        "trunk_geoms": np.flatnonzero(model.geom_bodyid == root_id),
        "floor_geom": model.geom("floor").id,
        "mass": float(model.body_mass.sum()),
        "passive_joints": passive,
    }
    return model, info


def standing_height(model, info, q0):
    """Base z at which the lowest collision point touches z = 0 in pose q0 (oriented bounding
    boxes of the geoms: exact for spheres and boxes, a little low for cylinders/capsules)."""
    import mujoco
    d = mujoco.MjData(model)
    d.qpos[3] = 1.0
    d.qpos[info["qadr"]] = q0
    mujoco.mj_kinematics(model, d)
    robot = model.geom_bodyid != 0
    c, h = model.geom_aabb[robot, :3], model.geom_aabb[robot, 3:]
    R = d.geom_xmat[robot].reshape(-1, 3, 3)
    zc = d.geom_xpos[robot, 2] + np.einsum("nk,nk->n", R[:, 2, :], c)
    return float(-(zc - np.einsum("nk,nk->n", np.abs(R[:, 2, :]), h)).min())


def _mujoco_warning(msg):
    """MuJoCo's warnings go to stderr instead of a MUJOCO_LOG.TXT in the working directory
    (the episode's failure check reads MuJoCo's warning counters)."""
    print(f"MuJoCo warning: {msg}", file=sys.stderr)


class Robot:
    """One MuJoCo simulation of the robot under the explicit PD law."""

    def __init__(self, model, info, card, clearance=SPAWN_CLEARANCE):
        import mujoco
        mujoco.set_mju_user_warning(_mujoco_warning)
        self.mj, self.m, self.d = mujoco, model, mujoco.MjData(model)
        self.qadr, self.dadr = info["qadr"], info["dadr"]
        self.trunk, self.floor = info["trunk_geoms"], info["floor_geom"]
        self.kp, self.kd, self.tmax = card["kp"], card["kd"], card["torque_limits"]
        self.q0, self.z0 = card["default_joint_pos"], card["spawn_height"] + clearance
        self.dt, self.decim, self.thr = card["sim_dt"], card["decimation"], card["contact_threshold"]
        self._f6 = np.zeros(6)

    def reset(self):
        """Base at (0, 0, spawn_height + clearance), yaw 0, joints at the default pose, at rest."""
        d = self.d
        self.mj.mj_resetData(self.m, d)  # zeroes velocities, qfrc_applied and warning counters
        d.qpos[:7] = [0, 0, self.z0, 1, 0, 0, 0]
        d.qpos[self.qadr] = self.q0
        self.mj.mj_forward(self.m, d)

    def advance(self, q_target):
        """`decimation` physics steps toward `q_target` (rad). Each recomputes the PD torque from
        the state at its start. Returns (positive work J, failure reason or None)."""
        d, work = self.d, 0.0
        for _ in range(self.decim):
            q, qd = d.qpos[self.qadr], d.qvel[self.dadr]
            tau = np.clip(self.kp * (q_target - q) - self.kd * qd, -self.tmax, self.tmax)
            d.qfrc_applied[self.dadr] = tau
            work += float(np.maximum(tau * qd, 0.0).sum()) * self.dt
            self.mj.mj_step(self.m, d)
            why = self.failure()
            if why:
                return work, why
        return work, None

    def failure(self):
        """MuJoCo warning, non-finite state, or legged-rl's blow-up limits (speed, depth)."""
        d = self.d
        warned = [self.mj.mjtWarning(i).name for i in range(len(d.warning)) if d.warning[i].number > 0]
        if warned:
            return "MuJoCo warning " + ",".join(warned)
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "non-finite state"
        if np.linalg.norm(d.qvel[:3]) > MAX_SPEED:
            return "base faster than 100 m/s"
        if d.xpos[1:, 2].min() < -MAX_PENETRATION:
            return "a body 0.2 m below the floor"
        return None

    def state(self):
        """Base-frame linear velocity (m/s), base-frame angular velocity (rad/s), projected
        gravity, joint positions and velocities, base xy (world)."""
        d = self.d
        w, x, y, z = d.qpos[3:7] / np.linalg.norm(d.qpos[3:7])
        # rotation base → world; R^T maps world vectors into the base frame
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        return {
            "lin_vel": R.T @ d.qvel[0:3],  # free joint: world-frame velocity of the body origin
            "ang_vel": d.qvel[3:6].copy(),  # free joint: angular velocity already in the body frame
            "gravity": -R[2, :],  # R^T (0, 0, -1)
            "q": d.qpos[self.qadr].copy(), "qd": d.qvel[self.dadr].copy(),
            "xy": d.qpos[0:2].copy(),
        }

    def trunk_contact(self):
        """Any floor contact of a root-body geom with normal force > sim.contact_threshold (N),
        from the last physics step (legged-rl's `base_contact`)."""
        d, n = self.d, self.d.ncon
        if n == 0:
            return False
        g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
        hit = (np.isin(g1, self.trunk) & (g2 == self.floor)) | (np.isin(g2, self.trunk) & (g1 == self.floor))
        for i in np.flatnonzero(hit):
            self.mj.mj_contactForce(self.m, d, int(i), self._f6)
            if self._f6[0] > self.thr:
                return True
        return False


# --------------------------------------------------------------------------------------------
# Policy and observation
# --------------------------------------------------------------------------------------------

class Policy:
    """The ONNX network under onnxruntime (CPU, one thread), with recurrent state if the card says."""

    def __init__(self, path, card):
        import onnxruntime as ort
        io = card["io"]
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = 1
        try:
            self.sess = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        except Exception as e:
            raise CardError(f"onnxruntime cannot load {path}: {e}")
        ins = {i.name: i.shape for i in self.sess.get_inputs()}
        outs = {o.name: o.shape for o in self.sess.get_outputs()}
        # name → (card field, width)
        want_in = {io["obs"]: ("io.obs", card["obs_dim"])}
        want_out = {io["actions"]: ("io.actions", card["act_dim"])}
        if io["state_in"] is not None:
            want_in[io["state_in"]] = ("io.state_in", io["state_dim"])
            want_out[io["state_out"]] = ("io.state_out", io["state_dim"])
        for kind, have, want in (("input", ins, want_in), ("output", outs, want_out)):
            for name, (fld, width) in want.items():
                if name not in have:
                    raise CardError(f"card field `{fld}` names ONNX {kind} `{name}`, but {path} has {kind}s {list(have)}")
                w = have[name][-1] if have[name] else None
                if isinstance(w, int) and w != width:
                    raise CardError(f"ONNX {kind} `{name}` of {path} has width {w}, the card ({fld}) says {width}")
        extra = set(ins) - set(want_in)
        if extra:
            raise CardError(f"ONNX inputs {sorted(extra)} of {path} are not named by the card's io")
        self.io, self.names = io, list(want_out)
        self.act_dim, self.state = card["act_dim"], None
        self.reset()

    def reset(self):
        if self.io["state_in"] is not None:
            self.state = np.zeros((1, self.io["state_dim"]), dtype=np.float32)

    def __call__(self, obs):
        feed = {self.io["obs"]: obs.reshape(1, -1).astype(np.float32)}
        if self.state is not None:
            feed[self.io["state_in"]] = self.state
        res = self.sess.run(self.names, feed)
        a = np.asarray(res[0], dtype=np.float64).reshape(-1)
        if a.size != self.act_dim:
            raise CardError(f"ONNX output `{self.io['actions']}` gave {a.size} values, the card says {self.act_dim}")
        if self.state is not None:
            self.state = np.asarray(res[1], dtype=np.float32).reshape(1, -1)
        return a


def build_obs(card, s, cmd, history):
    """The observation vector in card order: each term (raw − offset)·scale, then clipped to
    ±observation.clip. `s` is Robot.state(), `history` the last K clipped actions (most recent first)."""
    raw = {"base_lin_vel": s["lin_vel"], "base_ang_vel": s["ang_vel"], "projected_gravity": s["gravity"],
           "velocity_commands": cmd, "joint_pos_rel": s["q"] - card["default_joint_pos"],
           "joint_vel": s["qd"], "last_action": history}
    obs = np.zeros(card["obs_dim"])
    for name, start, n, scale, offset in card["terms"]:
        obs[start:start + n] = (raw[name][:n] - offset) * scale
    return np.clip(obs, -card["obs_clip"], card["obs_clip"]).astype(np.float32)


# --------------------------------------------------------------------------------------------
# Episodes and the sweep
# --------------------------------------------------------------------------------------------

def run_episode(robot, policy, card, cmd, steps):
    """One episode under a fixed command, mirroring legged-rl's step order: clip action →
    targets → decimation PD substeps → read state → statistics → fall check → observation."""
    nj, cmd = len(card["joint_names"]), np.asarray(cmd, dtype=np.float64)
    k = sum(n for name, _, n, _, _ in card["terms"] if name == "last_action")
    history = np.zeros(max(k, nj))
    robot.reset()
    policy.reset()
    obs = build_obs(card, robot.state(), cmd, history)
    ep = {"lin": 0.0, "yaw": 0.0, "work": 0.0, "dist": 0.0, "steps": 0, "fell": False, "why": None}
    for _ in range(steps):
        a = np.clip(policy(obs), -card["act_clip"], card["act_clip"])
        before = robot.d.qpos[0:2].copy()
        work, why = robot.advance(card["default_joint_pos"] + card["act_scale"] * a)
        if why:  # a failed step ends the episode as a fall and adds no statistics (as in Rust)
            ep.update(fell=True, why=why)
            break
        s = robot.state()
        ep["work"] += work
        ep["dist"] += float(np.linalg.norm(s["xy"] - before))
        ep["lin"] += float(np.linalg.norm(s["lin_vel"][:2] - cmd[:2]))
        ep["yaw"] += abs(float(s["ang_vel"][2] - cmd[2]))
        ep["steps"] += 1
        history[nj:] = history[:-nj]
        history[:nj] = a
        if robot.trunk_contact():
            ep.update(fell=True, why="trunk contact")
            break
        if s["gravity"][2] > 0:
            ep.update(fell=True, why="flip")
            break
        obs = build_obs(card, s, cmd, history)
    ep["lin"] /= max(ep["steps"], 1)
    ep["yaw"] /= max(ep["steps"], 1)
    return ep


def summarize(per_command, cot=None):
    """eval.json fields from per_command rows [[vx, vy, yaw], lin, yaw, fell, steps] (also
    fills the newer fields of an older Rust file)."""
    n = max(len(per_command), 1)
    rows = [(c, float(l), float(y), bool(f), int(s)) for c, l, y, f, s in per_command]
    return {
        "lin_vel_error": sum(r[1] for r in rows) / n,
        "yaw_rate_error": sum(r[2] for r in rows) / n,
        "fall_rate": sum(r[3] for r in rows) / n,
        "cot": cot,
        "mean_episode_length": sum(r[4] for r in rows) / n,
        "per_command": [[list(c), l, y, f, s] for c, l, y, f, s in rows],
        "worst_lin_vel_error": max((r[1] for r in rows), default=0.0),
        "worst_yaw_rate_error": max((r[2] for r in rows), default=0.0),
        "fell_commands": [list(r[0]) for r in rows if r[3]],
        "solved": sum(1 for r in rows if r[1] <= SOLVED_LIN and r[2] <= SOLVED_YAW and not r[3]),
        "num_commands": len(rows),
    }


def sweep(card, model, info, policy, commands, seconds, clearance=SPAWN_CLEARANCE):
    robot = Robot(model, info, card, clearance)
    steps = max(1, round(seconds / card["policy_dt"]))
    rows, cots, failed = [], [], []
    for i, cmd in enumerate(commands):
        ep = run_episode(robot, policy, card, cmd, steps)
        if ep["why"] not in (None, "trunk contact", "flip"):
            failed.append((cmd, ep["why"]))
        rows.append([cmd, ep["lin"], ep["yaw"], ep["fell"], ep["steps"]])
        if math.hypot(cmd[0], cmd[1]) >= 0.5 and ep["dist"] > 0:
            cots.append(ep["work"] / (info["mass"] * G * ep["dist"]))
        end = f"fell ({ep['why']})" if ep["fell"] else "ok"
        print(f"[{i + 1:2d}/{len(commands)}] cmd ({cmd[0]:+.1f}, {cmd[1]:+.1f}, {cmd[2]:+.1f}): lin {ep['lin']:.3f} "
              f"yaw {ep['yaw']:.3f} steps {ep['steps']:4d}/{steps} dist {ep['dist']:.2f} m  {end}", flush=True)
    for cmd, why in failed:
        print(f"note: command {cmd} ended by a simulation failure ({why}), counted as a fall")
    return summarize(rows, sum(cots) / len(cots) if cots else float("nan"))


# --------------------------------------------------------------------------------------------
# Output and comparison
# --------------------------------------------------------------------------------------------

def json_safe(x):
    """NaN → null (serde_json writes non-finite f64 as null)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [json_safe(v) for v in x]
    return x


def num(x):
    return float("nan") if x is None else float(x)


def load_rust_eval(rust_path):
    """The Rust eval.json, with the newer fields computed from per_command when absent."""
    try:
        with open(rust_path) as f:
            r = json.load(f)
        pc = r["per_command"]
        ru = summarize(pc, num(r.get("cot")))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CardError(f"cannot read the Rust eval {rust_path} (needs `per_command` rows): {e}")
    # the file's own figures when present
    for k in ("lin_vel_error", "yaw_rate_error", "fall_rate", "mean_episode_length", "worst_lin_vel_error", "worst_yaw_rate_error"):
        ru[k] = num(r.get(k, ru[k]))
    for k in ("solved", "num_commands", "fell_commands"):
        ru[k] = r.get(k, ru[k])
    return ru


def compare(mj, ru, rust_path):
    """Markdown table rapier (`ru`, from load_rust_eval) vs MuJoCo (`mj`)."""
    fmt = lambda v: "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else (f"{v:.3f}" if isinstance(v, float) else str(v))
    ratio = lambda a, b: f"{a / b:.2f}" if b and math.isfinite(a) and math.isfinite(b) else "n/a"
    lines = [f"# Sim-to-sim: rapier (`{rust_path}`) vs MuJoCo", "",
             "| figure | rapier | MuJoCo | MuJoCo/rapier |", "|---|---|---|---|"]
    for k in ("lin_vel_error", "yaw_rate_error", "fall_rate", "cot", "mean_episode_length", "solved",
              "num_commands", "worst_lin_vel_error", "worst_yaw_rate_error"):
        a, b = ru[k], mj[k]
        rat = ratio(num(b), num(a)) if k in ("lin_vel_error", "yaw_rate_error", "cot") else ""
        lines.append(f"| {k} | {fmt(a)} | {fmt(b)} | {rat} |")
    if ru["num_commands"] != mj["num_commands"]:
        lines += ["", f"Note: the files cover {ru['num_commands']} (rapier) and {mj['num_commands']} (MuJoCo) commands."]
    key = lambda c: tuple(round(float(v), 3) for v in c)
    rmap = {key(row[0]): row for row in ru["per_command"]}
    diff = []
    for c, l, y, f, s in mj["per_command"]:
        rr = rmap.get(key(c))
        if rr and (rr[3] or f or abs(rr[1] - l) > 0.1 or abs(rr[2] - y) > 0.1):
            diff.append(f"| ({c[0]:+.1f}, {c[1]:+.1f}, {c[2]:+.1f}) | {rr[1]:.3f} / {l:.3f} | {rr[2]:.3f} / {y:.3f} | "
                        f"{'yes' if rr[3] else 'no'} / {'yes' if f else 'no'} | {rr[4]} / {s} |")
    lines += ["", "Commands where either simulator fell or an error differs by more than 0.1 (rapier / MuJoCo):", ""]
    if diff:
        lines += ["| command (vx, vy, yaw) | lin err | yaw err | fell | steps |", "|---|---|---|---|---|"] + diff
    else:
        lines.append("none")
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = argparse.ArgumentParser(description="Run a legged-rl policy card's walk sweep in MuJoCo.")
    p.add_argument("--card", required=True, help="policy.json written by legged-rl's exporter")
    p.add_argument("--onnx", help="the network (default: card `onnx`, relative to the card)")
    p.add_argument("--out", help="eval JSON to write (default: eval_mujoco.json beside the card)")
    p.add_argument("--compare", metavar="RUST_EVAL_JSON", help="eval.json of the rapier run: print and write sim2sim.md")
    p.add_argument("--commands", type=int, help="use only the first N of the 45 sweep commands")
    p.add_argument("--seconds", type=float, help="episode length, s (default: card episode.length_s)")
    p.add_argument("--spawn-clearance", type=float, default=SPAWN_CLEARANCE,
                   help="spawn the base this far above robot.spawn_height, m (default 0.01, as legged-rl)")
    p.add_argument("--armature", type=float, default=0.0, help="joint armature, kg·m² (default 0, as rapier's impulse joints)")
    p.add_argument("--cone", choices=("pyramidal", "elliptic"), default="elliptic", help="MuJoCo friction cone (default elliptic)")
    p.add_argument("--impratio", type=float, default=100.0, help="MuJoCo friction-to-normal impedance ratio (default 100)")
    p.add_argument("--integrator", choices=("euler", "implicitfast", "rk4"), default="euler", help="MuJoCo integrator")
    a = p.parse_args(argv)
    try:
        card = load_card(a.card)
        cmds = sweep_commands()
        if a.commands is not None:
            if not 1 <= a.commands <= len(cmds):
                raise CardError(f"--commands must lie in 1..{len(cmds)}, got {a.commands}")
            cmds = cmds[:a.commands]
        seconds = card["length_s"] if a.seconds is None else a.seconds
        if seconds <= 0:
            raise CardError(f"the episode length must be > 0 s, got {seconds}")
        rust = load_rust_eval(a.compare) if a.compare else None  # fail before the sweep, not after
        model, info = build_model(card, a.armature, a.cone, a.impratio, a.integrator)
        policy = Policy(a.onnx or card["onnx"], card)
        import mujoco
        import onnxruntime
        print(f"mujoco {mujoco.__version__}, onnxruntime {onnxruntime.__version__}; task `{card['task']}`, "
              f"{len(card['joint_names'])} joints, dt {card['sim_dt']} s × {card['decimation']}, cone {a.cone}, impratio {a.impratio:g}, "
              f"integrator {a.integrator}, armature {a.armature}")
        print(f"mass: MuJoCo model {info['mass']:.3f} kg, card robot.mass {card['mass']:.3f} kg")
        if abs(info["mass"] - card["mass"]) > 0.01 * card["mass"]:
            print("warning: the masses differ by more than 1 % (CoT uses the MuJoCo mass)")
        stand = standing_height(model, info, card["default_joint_pos"])
        print(f"standing height in MuJoCo (lowest collision point on the floor) {stand:.4f} m, card spawn_height "
              f"{card['spawn_height']:.4f} m, spawn at {card['spawn_height'] + a.spawn_clearance:.4f} m")
        if abs(stand - card["spawn_height"]) > 0.02:
            print("warning: spawn_height is more than 2 cm from the standing height")
        if info["passive_joints"]:
            print(f"warning: joints {info['passive_joints']} are not in robot.joint_names and stay passive")
        mj = sweep(card, model, info, policy, cmds, seconds, a.spawn_clearance)
        out = a.out or os.path.join(os.path.dirname(os.path.abspath(a.card)), "eval_mujoco.json")
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        with open(out, "w") as f:
            json.dump(json_safe(mj), f, indent=1)
        print(f"lin_vel_error {mj['lin_vel_error']:.3f}  yaw_rate_error {mj['yaw_rate_error']:.3f}  fall_rate "
              f"{mj['fall_rate']:.3f}  cot {mj['cot']:.3f}  solved {mj['solved']}/{mj['num_commands']}  → {out}")
        if a.compare:
            md = compare(mj, rust, a.compare)
            md_path = os.path.join(os.path.dirname(os.path.abspath(out)), "sim2sim.md")
            with open(md_path, "w") as f:
                f.write(md)
            print(md + f"(written to {md_path})")
    except CardError as e:
        print(f"sim2sim: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
