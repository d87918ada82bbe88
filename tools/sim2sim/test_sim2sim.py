"""Self-test of the MuJoCo sim-to-sim checker: `python -m unittest` in tools/sim2sim (needs the
packages of requirements.txt and requirements-test.txt). Builds the card of legged-rl's Go2 and
small ONNX networks in a temporary folder; runs in about half a minute."""

import json
import os
import shutil
import struct
import tempfile
import unittest

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

import sim2sim

HERE = os.path.dirname(os.path.abspath(__file__))
GO2_URDF = os.path.normpath(os.path.join(HERE, "..", "..", "assets", "robots", "go2", "go2.urdf"))
LEGS = ("FR", "FL", "RR", "RL")
JOINTS = [f"{leg}_{j}_joint" for leg in LEGS for j in ("hip", "thigh", "calf")]


def go2_card(onnx_name="policy.onnx"):
    """The card legged-rl writes for the walk task on its Go2 (48-value observation)."""
    nj = 12
    term = lambda name, start, n, s: {"name": name, "start": start, "len": n, "scale": [s] * n, "offset": [0.0] * n}
    return {
        "format": "legged-rl policy card", "version": 1, "task": "walk", "onnx": onnx_name,
        "io": {"obs": "obs", "actions": "actions", "state_in": None, "state_out": None, "state_dim": 0},
        "observation": {"dim": 48, "clip": 100.0, "terms": [
            term("base_lin_vel", 0, 3, 2.0), term("base_ang_vel", 3, 3, 0.25), term("projected_gravity", 6, 3, 1.0),
            {"name": "velocity_commands", "start": 9, "len": 3, "scale": [2.0, 2.0, 0.25], "offset": [0, 0, 0]},
            term("joint_pos_rel", 12, nj, 1.0), term("joint_vel", 24, nj, 0.05), term("last_action", 36, nj, 1.0)]},
        "action": {"dim": nj, "clip": 100.0, "scale": 0.25, "kind": "joint_position_offset"},
        "robot": {"urdf": GO2_URDF, "joint_names": list(JOINTS),
                  "foot_names": [f"{leg}_foot" for leg in LEGS],
                  "default_joint_pos": [-0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5],
                  "kp": [25.0] * nj, "kd": [0.5] * nj, "torque_limits": [23.7, 23.7, 45.43] * 4,
                  "mass": 15.017, "spawn_height": 0.3345},
        "control": {"sim_dt": 0.005, "decimation": 4, "policy_dt": 0.02},
        "sim": {"friction": 1.0, "contact_threshold": 1.0},
        "episode": {"length_s": 20.0},
    }


def mlp_onnx(path, obs_dim, act_dim, hidden=32, seed=0, zero=False, in_name="obs", out_name="actions"):
    """obs [1, obs_dim] → Linear → ELU → Linear → actions [1, act_dim]; random weights (or zero
    output layer, so the actions are exactly 0)."""
    rng = np.random.default_rng(seed)
    w1 = (rng.standard_normal((obs_dim, hidden)) / np.sqrt(obs_dim)).astype(np.float32)
    w2 = (rng.standard_normal((hidden, act_dim)) * (0.0 if zero else 0.3 / np.sqrt(hidden))).astype(np.float32)
    inits = [numpy_helper.from_array(w1, "w1"), numpy_helper.from_array(np.zeros(hidden, np.float32), "b1"),
             numpy_helper.from_array(w2, "w2"), numpy_helper.from_array(np.zeros(act_dim, np.float32), "b2")]
    nodes = [helper.make_node("Gemm", [in_name, "w1", "b1"], ["h"]), helper.make_node("Elu", ["h"], ["e"]),
             helper.make_node("Gemm", ["e", "w2", "b2"], [out_name])]
    graph = helper.make_graph(nodes, "mlp", [helper.make_tensor_value_info(in_name, TensorProto.FLOAT, ["batch", obs_dim])],
                              [helper.make_tensor_value_info(out_name, TensorProto.FLOAT, ["batch", act_dim])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, path)


def write_box_stl(path, size):
    """A binary STL of a box of `size` (m) centred on the origin."""
    h = np.asarray(size) / 2
    v = np.array([[x, y, z] for x in (-h[0], h[0]) for y in (-h[1], h[1]) for z in (-h[2], h[2])], np.float32)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
             (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        for tri in faces:
            f.write(struct.pack("<3f", 0, 0, 0) + v[list(tri)].tobytes() + b"\0\0")


class Sim2SimTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.dir = tempfile.mkdtemp(prefix="sim2sim-test-")
        cls.card_path = cls.write_card(go2_card())
        mlp_onnx(os.path.join(cls.dir, "policy.onnx"), 48, 12)
        mlp_onnx(os.path.join(cls.dir, "zero.onnx"), 48, 12, zero=True)

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.dir, ignore_errors=True)

    @classmethod
    def write_card(cls, card, name="policy.json"):
        path = os.path.join(cls.dir, name)
        with open(path, "w") as f:
            json.dump(card, f)
        return path

    def test_eval_json_fields(self):
        out = os.path.join(self.dir, "eval_mujoco.json")
        rc = sim2sim.main(["--card", self.card_path, "--commands", "2", "--seconds", "1", "--out", out])
        self.assertEqual(rc, 0)
        with open(out) as f:
            ev = json.load(f)
        for k in ("lin_vel_error", "yaw_rate_error", "fall_rate", "mean_episode_length",
                  "worst_lin_vel_error", "worst_yaw_rate_error"):
            self.assertIsInstance(ev[k], float, k)
        self.assertTrue(ev["cot"] is None or isinstance(ev["cot"], float))
        self.assertIsInstance(ev["solved"], int)
        self.assertEqual(ev["num_commands"], 2)
        self.assertIsInstance(ev["fell_commands"], list)
        self.assertEqual(len(ev["per_command"]), 2)
        for row, cmd in zip(ev["per_command"], sim2sim.sweep_commands()[:2]):
            self.assertEqual(row[0], cmd)
            self.assertIsInstance(row[1], float)
            self.assertIsInstance(row[2], float)
            self.assertIsInstance(row[3], bool)
            self.assertIsInstance(row[4], int)
            self.assertTrue(1 <= row[4] <= 50)
        self.assertEqual(set(ev), {"lin_vel_error", "yaw_rate_error", "fall_rate", "cot", "mean_episode_length",
                                   "per_command", "worst_lin_vel_error", "worst_yaw_rate_error", "fell_commands",
                                   "solved", "num_commands"})
        # --compare against itself (fields of an older Rust file only): ratios 1, markdown written
        old = {k: ev[k] for k in ("lin_vel_error", "yaw_rate_error", "fall_rate", "cot", "mean_episode_length", "per_command")}
        rust = os.path.join(self.dir, "eval_rust.json")
        with open(rust, "w") as f:
            json.dump(old, f)
        rc = sim2sim.main(["--card", self.card_path, "--commands", "2", "--seconds", "1", "--out", out, "--compare", rust])
        self.assertEqual(rc, 0)
        with open(os.path.join(self.dir, "sim2sim.md")) as f:
            md = f.read()
        self.assertIn("| solved |", md)

    def stand(self, kp, kd, seconds=2.0):
        """Holds the default pose (a zero-action policy) with gains kp, kd; returns the base
        heights of every policy step, the final state and the card."""
        card = sim2sim.load_card(self.card_path)
        card["kp"][:], card["kd"][:] = kp, kd
        model, info = sim2sim.build_model(card)
        self.assertAlmostEqual(info["mass"], 15.017, places=2)
        policy = sim2sim.Policy(os.path.join(self.dir, "zero.onnx"), card)
        robot = sim2sim.Robot(model, info, card)
        robot.reset()
        z = []
        for _ in range(round(seconds / card["policy_dt"])):
            a = policy(np.zeros(48, np.float32))
            self.assertEqual(float(np.abs(a).max()), 0.0)
            _, why = robot.advance(card["default_joint_pos"] + card["act_scale"] * a)
            self.assertIsNone(why)
            self.assertFalse(robot.trunk_contact())
            z.append(float(robot.d.qpos[2]))
        s = robot.state()
        dq = s["q"] - card["default_joint_pos"]
        print(f"\nstand kp {kp} kd {kd}: spawn_height {card['spawn_height']:.4f} m (dropped from {robot.z0:.4f}), z(1 s) {z[len(z) // 2 - 1]:.4f}, "
              f"z(2 s) {z[-1]:.4f}, min {min(z):.4f}, max |z - spawn_height| {max(abs(v - card['spawn_height']) for v in z) * 1000:.1f} mm, "
              f"gravity z {s['gravity'][2]:.4f}, |v| {np.linalg.norm(s['lin_vel']):.4f} m/s, "
              f"max |dq| hip {np.abs(dq[0::3]).max():.3f} thigh {np.abs(dq[1::3]).max():.3f} calf {np.abs(dq[2::3]).max():.3f} rad")
        return z, s, dq, card, robot, policy

    def test_zero_action_stands(self):
        """Stiff gains: the base stays within 5 cm of the card's spawn_height, the height at which
        the feet rest (the model's geometry and the PD law are right). The robot is dropped from
        1 cm above it, as legged-rl does."""
        z, s, dq, card, _, _ = self.stand(100.0, 1.0)
        self.assertLess(max(abs(v - card["spawn_height"]) for v in z), 0.05)
        self.assertLess(np.abs(dq).max(), 0.1)
        self.assertLess(s["gravity"][2], -0.99)

    def test_zero_action_stands_card_gains(self):
        """The card's Kp 25 / Kd 0.5: no fall in 2 s at command (0, 0, 0), upright, settled. The
        base settles ≈ 5 cm below spawn_height (≈ 7 cm at the first undershoot): the static PD sag of ≈ 0.25 rad at the calves (the weight
        needs ≈ 6 N·m per knee; docs/physics.md), physics in any simulator. No creep: the height
        changes < 5 mm from 1 s to 2 s and the hips splay < 0.05 rad (with MuJoCo's pyramidal cone
        and impratio 1 the stance feet slide and the hips splay ≈ 0.25 rad in 5 s)."""
        z, s, dq, card, robot, policy = self.stand(25.0, 0.5)
        settled = z[len(z) // 2 - 1:]  # t in [1, 2] s (the drop from spawn undershoots first)
        self.assertLess(max(abs(v - card["spawn_height"]) for v in settled), 0.06)
        self.assertGreater(min(z), card["spawn_height"] - 0.09)
        self.assertLess(abs(z[-1] - z[len(z) // 2 - 1]), 0.005)
        self.assertLess(np.abs(dq[0::3]).max(), 0.05)
        self.assertLess(np.abs(dq[2::3]).max(), 0.35)
        self.assertLess(s["gravity"][2], -0.99)
        self.assertLess(np.linalg.norm(s["lin_vel"]), 0.05)
        # the same through the episode runner (fixed command (0, 0, 0), 2 s)
        ep = sim2sim.run_episode(robot, policy, card, [0.0, 0.0, 0.0], 100)
        self.assertFalse(ep["fell"], ep["why"])
        self.assertEqual(ep["steps"], 100)
        self.assertLess(ep["lin"], 0.15)  # the settling transient moves the base a little

    def test_failure_is_a_fall(self):
        """A policy emitting NaN makes MuJoCo warn: the episode ends as a fall, with no statistics."""
        class NanPolicy:
            def reset(self):
                pass

            def __call__(self, obs):
                return np.full(12, np.nan)

        card = sim2sim.load_card(self.card_path)
        model, info = sim2sim.build_model(card)
        ep = sim2sim.run_episode(sim2sim.Robot(model, info, card), NanPolicy(), card, [0.5, 0.0, 0.0], 50)
        self.assertTrue(ep["fell"])
        self.assertIn("MuJoCo warning", ep["why"])
        self.assertEqual(ep["steps"], 0)

    def test_observation_layout(self):
        card = sim2sim.load_card(self.card_path)
        model, info = sim2sim.build_model(card)
        robot = sim2sim.Robot(model, info, card)
        robot.reset()
        hist = np.arange(12, dtype=float) / 10
        obs = sim2sim.build_obs(card, robot.state(), np.array([0.5, -0.5, 1.0]), hist)
        self.assertEqual(obs.dtype, np.float32)
        np.testing.assert_allclose(obs[6:9], [0, 0, -1], atol=1e-6)
        np.testing.assert_allclose(obs[9:12], [1.0, -1.0, 0.25], atol=1e-6)
        np.testing.assert_allclose(obs[12:24], 0, atol=1e-9)
        np.testing.assert_allclose(obs[36:48], hist, atol=1e-6)
        # a yawed, rolled base with a world-frame velocity: base-frame values
        robot.d.qpos[3:7] = [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)]  # yaw +90°
        robot.d.qvel[0:3] = [1.0, 0.0, 0.0]  # world +x = base −y
        robot.d.qvel[3:6] = [0.0, 0.0, 0.7]
        s = robot.state()
        np.testing.assert_allclose(s["lin_vel"], [0, -1, 0], atol=1e-9)
        np.testing.assert_allclose(s["ang_vel"], [0, 0, 0.7], atol=1e-9)

    def test_recurrent_state(self):
        """io.state_in / state_out: fed from zeros at reset, carried from step to step."""
        path = os.path.join(self.dir, "rnn.onnx")
        one = numpy_helper.from_array(np.ones((1, 8), np.float32), "one")
        w = numpy_helper.from_array(np.zeros((48, 12), np.float32), "w")
        nodes = [helper.make_node("Add", ["h_in", "one"], ["h_out"]), helper.make_node("MatMul", ["obs", "w"], ["actions"])]
        io = lambda name, n: helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, n])
        graph = helper.make_graph(nodes, "rnn", [io("obs", 48), io("h_in", 8)], [io("actions", 12), io("h_out", 8)], [one, w])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        model.ir_version = 8
        onnx.save(model, path)
        c = go2_card()
        c["io"].update(state_in="h_in", state_out="h_out", state_dim=8)
        card = sim2sim.load_card(self.write_card(c, "rnn.json"))
        policy = sim2sim.Policy(path, card)
        for _ in range(3):
            policy(np.zeros(48, np.float32))
        np.testing.assert_array_equal(policy.state, np.full((1, 8), 3.0))
        policy.reset()
        np.testing.assert_array_equal(policy.state, np.zeros((1, 8)))
        c["io"]["state_dim"] = 9
        with self.assertRaises(sim2sim.CardError) as cm:
            sim2sim.Policy(path, sim2sim.load_card(self.write_card(c, "rnn.json")))
        self.assertIn("h_in", str(cm.exception))

    def test_collision_mesh_urdf(self):
        """A URDF whose trunk collision is a `package://` STL mesh and whose visuals point at
        missing files: the visuals are dropped, the mesh is found and simulated."""
        pkg = os.path.join(self.dir, "fake_description")
        os.makedirs(os.path.join(pkg, "meshes"), exist_ok=True)
        os.makedirs(os.path.join(pkg, "urdf"), exist_ok=True)
        write_box_stl(os.path.join(pkg, "meshes", "trunk.stl"), [0.3762, 0.0935, 0.114])
        with open(GO2_URDF) as f:
            text = f.read()
        box = '<geometry><box size="0.3762 0.0935 0.114"/></geometry>'
        self.assertIn(box, text)
        text = text.replace(box, '<geometry><mesh filename="package://fake_description/meshes/trunk.stl"/></geometry>', 1)
        text = text.replace('<link name="FR_hip">', '<link name="FR_hip"><visual><geometry>'
                            '<mesh filename="package://fake_description/dae/hip.dae"/></geometry></visual>', 1)
        urdf = os.path.join(pkg, "urdf", "robot.urdf")
        with open(urdf, "w") as f:
            f.write(text)
        card = go2_card()
        card["robot"]["urdf"] = os.path.relpath(urdf, self.dir)  # relative to the card
        card = sim2sim.load_card(self.write_card(card, "mesh.json"))
        model, info = sim2sim.build_model(card)
        import mujoco
        types = model.geom_type[info["trunk_geoms"]]
        self.assertIn(mujoco.mjtGeom.mjGEOM_MESH, types)
        self.assertAlmostEqual(sim2sim.standing_height(model, info, card["default_joint_pos"]), 0.3345, places=3)

    def expect_error(self, card, words, onnx_path=None):
        path = self.write_card(card, "bad.json")
        argv = ["--card", path, "--commands", "1", "--seconds", "0.1", "--out", os.path.join(self.dir, "bad_eval.json")]
        if onnx_path:
            argv += ["--onnx", onnx_path]
        with self.assertRaises(sim2sim.CardError) as cm:
            c = sim2sim.load_card(path)
            m, info = sim2sim.build_model(c)
            sim2sim.Policy(onnx_path or c["onnx"], c)
        for w in words:
            self.assertIn(w, str(cm.exception))
        self.assertEqual(sim2sim.main(argv), 2)  # and main reports it without a traceback

    def test_clear_errors(self):
        c = go2_card()
        del c["robot"]["kp"]
        self.expect_error(c, ["robot.kp", "missing"])
        c = go2_card()
        c["control"]["sim_dt"] = "fast"
        self.expect_error(c, ["control.sim_dt"])
        c = go2_card()
        c["observation"]["terms"][6]["name"] = "height_scan"
        self.expect_error(c, ["height_scan"])
        c = go2_card()
        c["robot"] = None
        self.expect_error(c, ["robot"])
        c = go2_card()
        c["io"]["obs"] = "observations"
        self.expect_error(c, ["observations", "obs"])
        wide = os.path.join(self.dir, "wide.onnx")
        mlp_onnx(wide, 50, 12)
        self.expect_error(go2_card(), ["width 50", "48"], onnx_path=wide)
        c = go2_card()
        c["robot"]["joint_names"][0] = "FR_hip"
        self.expect_error(c, ["FR_hip", "robot.joint_names"])
        # a zero-length unknown term is accepted
        c = go2_card()
        c["observation"]["terms"].append({"name": "height_scan", "start": 48, "len": 0, "scale": [], "offset": []})
        sim2sim.load_card(self.write_card(c, "ok.json"))


if __name__ == "__main__":
    unittest.main()
