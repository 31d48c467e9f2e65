#!/usr/bin/env python3
"""Golden rigid-body dynamics of the built-in UR5 / UR5e, from Pinocchio (PyPI package `pin`).

Builds each arm from the same standard-DH table and inertial data as skind's
`RobotModel::ur5()` / `ur5e()` (src/model/robot.rs), independently of skind's code, and writes
M(q), C(q, qd) qd, G(q) and inverse dynamics tau(q, qd, qdd) for fixed pseudo-random states to
tests/data/dynamics_golden.json. The Rust test (tests/core/dynamics_golden.rs) also checks that the model
data stored in the file equals skind's built-in model, so the two cannot drift apart silently.

    python3 -m venv /tmp/pin && /tmp/pin/bin/pip install pin
    /tmp/pin/bin/python tools/golden/dynamics_golden.py > tests/data/dynamics_golden.json

DH convention: joint l turns about z of frame l-1; ^{l-1}T_l = Rot_z(q) Trans_z(d) Trans_x(a) Rot_x(alpha).
In Pinocchio, joint l's frame is frame l-1 turned by q_l about z (a revolute-z joint), so its
placement in joint l-1's frame is the constant part Trans_z(d) Trans_x(a) Rot_x(alpha) of row l-1,
and link l's data (given in DH frame l) is moved into joint l's frame by that row's constant part.
"""

import json
import math
import sys

import numpy as np
import pinocchio as pin

HALF_PI = math.pi / 2

UR_COMS = [
    [0.0, -0.02561, 0.00193],
    [0.2125, 0.0, 0.11336],
    [0.15, 0.0, 0.0265],
    [0.0, -0.0018, 0.01634],
    [0.0, 0.0018, 0.01634],
    [0.0, 0.0, -0.001159],
]
# (radius, length, axis) of the default solid-cylinder inertia of each link.
UR_SHAPES = [(0.06, 0.15, 1), (0.06, 0.425, 0), (0.05, 0.392, 0), (0.04, 0.12, 1), (0.04, 0.12, 1), (0.04, 0.04, 2)]

MODELS = {
    "ur5": {
        "dh": [(0.0, 0.089159, HALF_PI), (-0.425, 0.0, 0.0), (-0.39225, 0.0, 0.0),
               (0.0, 0.10915, HALF_PI), (0.0, 0.09465, -HALF_PI), (0.0, 0.0823, 0.0)],
        "mass": [3.7, 8.393, 2.33, 1.219, 1.219, 0.1879],
    },
    "ur5e": {
        "dh": [(0.0, 0.1625, HALF_PI), (-0.425, 0.0, 0.0), (-0.3922, 0.0, 0.0),
               (0.0, 0.1333, HALF_PI), (0.0, 0.0997, -HALF_PI), (0.0, 0.0996, 0.0)],
        "mass": [3.761, 8.058, 2.846, 1.37, 1.3, 0.365],
    },
}


def cylinder_inertia(m, r, h, axis):
    across = m * (3 * r * r + h * h) / 12.0
    i = [across, across, across]
    i[axis] = 0.5 * m * r * r
    return i + [0.0, 0.0, 0.0]  # ixx, iyy, izz, ixy, ixz, iyz


def dh_const(a, d, alpha):
    """Trans_z(d) Trans_x(a) Rot_x(alpha) as an SE3."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    rot = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]], dtype=float)
    return pin.SE3(rot, np.array([a, 0.0, d]))


def build(name):
    spec = MODELS[name]
    model = pin.Model()
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    links = []
    parent = 0
    placement = pin.SE3.Identity()
    for l in range(6):
        a, d, alpha = spec["dh"][l]
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{l + 1}")
        m = spec["mass"][l]
        com = UR_COMS[l]
        r, h, axis = UR_SHAPES[l]
        inertia = cylinder_inertia(m, r, h, axis)
        ixx, iyy, izz, ixy, ixz, iyz = inertia
        i_dh = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        x = dh_const(a, d, alpha)  # DH frame l expressed in joint l's frame
        lever = x.rotation @ np.array(com) + x.translation
        i_joint = x.rotation @ i_dh @ x.rotation.T
        model.appendBodyToJoint(jid, pin.Inertia(m, lever, i_joint), pin.SE3.Identity())
        links.append({"mass": m, "com": com, "inertia": inertia})
        parent = jid
        placement = x
    return model, spec, links


def main():
    rng = np.random.default_rng(20261213)
    out = {"generator": "tools/golden/dynamics_golden.py", "pinocchio": pin.__version__, "models": []}
    for name in ("ur5", "ur5e"):
        model, spec, links = build(name)
        data = model.createData()
        samples = []
        for _ in range(24):
            q = rng.uniform(-math.pi, math.pi, 6)
            qd = rng.uniform(-2.0, 2.0, 6)
            qdd = rng.uniform(-5.0, 5.0, 6)
            m = pin.crba(model, data, q)
            m = np.triu(m) + np.triu(m, 1).T
            g = pin.computeGeneralizedGravity(model, data, q).copy()
            nle = pin.nonLinearEffects(model, data, q, qd).copy()
            tau = pin.rnea(model, data, q, qd, qdd).copy()
            samples.append({
                "q": q.tolist(), "qd": qd.tolist(), "qdd": qdd.tolist(),
                "M": m.tolist(), "c": (nle - g).tolist(), "g": g.tolist(), "tau": tau.tolist(),
            })
        out["models"].append({
            "name": name,
            "dh": [{"a": a, "d": d, "alpha": al} for (a, d, al) in spec["dh"]],
            "links": links,
            "gravity": [0.0, 0.0, -9.81],
            "samples": samples,
        })
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
