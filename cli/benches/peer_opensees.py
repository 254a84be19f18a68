"""The peer of `cargo bench -p rths-cli --bench peer`: openseespy's Newmark
(average acceleration) on the seed's baseline shear building (Eq. 3.39)
under the same ground motion, timed in the same run as rths.

The building is M = diag(400.1, 355.3, 355.3) kg with its K and C as
zero-length springs and dashpots: between the ground and floor 1 and
between consecutive floors (611.1 kN/m each) and, for the rest of the
damping matrix, floor 1–3 and ground–floors 2 and 3 dashpots, so that the
assembled C equals Eq. 3.39's exactly.

usage: python3 peer_opensees.py <ground acceleration file, one value per line [m/s²]> <dt [s]> <rounds> <out dir>
prints one JSON object: ns per step of each round, without and with Node
recorders of displacement, velocity and acceleration (what a user gets),
and the peak relative displacement of each floor [m].
"""

import json
import os
import sys
import time

try:
    import openseespy.opensees as ops
except Exception as e:  # ImportError, or the RuntimeError of a missing libblas
    print(json.dumps({"missing": str(e)}))
    sys.exit(0)

MASS = [400.1, 355.3, 355.3]
# (node i, node j, stiffness [N/m], damping [N·s/m]): K and C of Eq. 3.39.
LINKS = [
    (0, 1, 611.1e3, 137.0),
    (1, 2, 611.1e3, 60.5),
    (2, 3, 611.1e3, 71.1),
    (1, 3, 0.0, 13.6),
    (0, 2, 0.0, 55.8),
    (0, 3, 0.0, 43.8),
]


def build(ag, dt, out_dir):
    ops.wipe()
    ops.model("basic", "-ndm", 1, "-ndf", 1)
    for i in range(4):
        ops.node(i, 0.0)
    ops.fix(0, 1)
    for i, m in enumerate(MASS):
        ops.mass(i + 1, m)
    for e, (a, b, k, c) in enumerate(LINKS):
        ops.uniaxialMaterial("Elastic", 10 + e, k)
        ops.uniaxialMaterial("Viscous", 20 + e, c, 1.0)
        ops.uniaxialMaterial("Parallel", 30 + e, 10 + e, 20 + e)
        ops.element("zeroLength", e + 1, a, b, "-mat", 30 + e, "-dir", 1)
    ops.timeSeries("Path", 1, "-dt", dt, "-values", *ag)
    # UniformExcitation drives the masses with −M·1·ag: relative motion.
    ops.pattern("UniformExcitation", 1, 1, "-accel", 1)
    ops.constraints("Plain")
    ops.numberer("Plain")
    ops.system("BandGeneral")
    ops.algorithm("Linear", "-factorOnce")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    if out_dir is not None:
        for q in ["disp", "vel", "accel"]:
            path = os.path.join(out_dir, f"{q}.out")
            ops.recorder("Node", "-file", path, "-node", 1, 2, 3, "-dof", 1, q)


def run(ag, dt, out_dir):
    build(ag, dt, out_dir)
    t = time.perf_counter()
    ops.analyze(len(ag) - 1, dt)
    elapsed = time.perf_counter() - t
    ops.wipe()  # closes the recorders
    return 1e9 * elapsed / (len(ag) - 1)


def main():
    path, dt, rounds, out_dir = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    with open(path) as f:
        ag = [float(line) for line in f if line.strip()]
    bare, recorded = [], []
    for _ in range(rounds):
        bare.append(run(ag, dt, None))
        recorded.append(run(ag, dt, out_dir))
    peak = [0.0, 0.0, 0.0]
    with open(os.path.join(out_dir, "disp.out")) as f:
        for line in f:
            for i, v in enumerate(line.split()[:3]):
                peak[i] = max(peak[i], abs(float(v)))
    print(json.dumps({"bare_ns": bare, "recorded_ns": recorded, "peak_m": peak}))


main()
