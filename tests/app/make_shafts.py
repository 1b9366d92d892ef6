#!/usr/bin/env python3
# Tool shafts marked in a phantom case's keyframes, for the ports tests (issue 15): a 5 mm tool
# pivoting about each TRUE port of ports.json, at four positions, each seen in up to three
# keyframes where its last 35 mm are in the image; its edges projected with the keyframes'
# TRUE poses (ground_truth/exploration_camera_from_scene.csv) and clicked with 1 px of noise.
#   make_shafts.py CASE OUT.json
import csv, json, math, random, sys
case, out = sys.argv[1:3]
random.seed(7)
kf = json.load(open(case + "/keyframes/keyframes.json"))
K = kf["camera_matrix"]
frames = [k["frame"] for k in kf["keyframes"]]
truth = {int(r["frame"]): r for r in csv.DictReader(open(case + "/ground_truth/exploration_camera_from_scene.csv"))}
def pose(f):
    r = truth[f]
    R = [[float(r["r%d%d" % (i, j)]) for j in range(3)] for i in range(3)]
    return R, [float(r["tx"]), float(r["ty"]), float(r["tz"])]
def apply(T, x):
    R, t = T
    return [sum(R[i][j] * x[j] for j in range(3)) + t[i] for i in range(3)]
def inv_apply(T, y):
    R, t = T
    d = [y[i] - t[i] for i in range(3)]
    return [sum(R[j][i] * d[j] for j in range(3)) for i in range(3)]
def sub(a, b): return [a[i] - b[i] for i in range(3)]
def add(a, b): return [a[i] + b[i] for i in range(3)]
def mul(a, s): return [x * s for x in a]
def dot(a, b): return sum(a[i] * b[i] for i in range(3))
def cross(a, b): return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
def unit(a): n = math.sqrt(dot(a, a)); return mul(a, 1 / n)
ports = json.load(open(case + "/ports.json"))
T0 = pose(ports["frame"])
# The organ's centre in the scene: where the keyframe cameras look (mean of their optical axes' points 120 mm ahead).
ahead = [inv_apply(pose(f), [0, 0, 120]) for f in frames]
centre = [sum(p[i] for p in ahead) / len(ahead) for i in range(3)]
views = frames[1:7] if len(frames) >= 7 else frames
result = {"schema_version": 1, "ports": []}
for port in ports["ports"]:
    P = inv_apply(T0, port["position_mm"])
    marks = []
    W, H = 2 * K[0][2], 2 * K[1][2]
    def edges_of(T, tip):
        Pc, Tc = apply(T, P), apply(T, tip)
        u = unit(sub(Tc, Pc))
        Pp = sub(Pc, mul(u, dot(Pc, u)))
        if dot(Pp, Pp) < 100: return None  # the camera on the shaft's line
        e = unit(Pp)
        phi = math.acos(2.5 / math.sqrt(dot(Pp, Pp)))
        L = math.sqrt(dot(sub(Tc, Pc), sub(Tc, Pc)))
        edges = []
        for a in (phi, -phi):
            n = add(mul(e, math.cos(a)), mul(cross(u, e), math.sin(a)))
            pts = []
            for back in (10.0, 35.0):
                X = sub(add(Pc, mul(u, L - back)), mul(n, 2.5))
                if X[2] <= 1: return None
                x, y = K[0][0] * X[0] / X[2] + K[0][2], K[1][1] * X[1] / X[2] + K[1][2]
                if not (5 < x < W - 5 and 5 < y < H - 5): return None
                pts.append([x + random.gauss(0, 1), y + random.gauss(0, 1)])
            edges.append(pts)
        return edges
    # Four tool positions, each seen in up to three keyframes where its last 35 mm are in the image.
    used = 0
    for attempt in range(2000):
        if used == 4: break
        tip = add(centre, [random.uniform(-40, 40), random.uniform(-25, 25), random.uniform(-5, 5)])
        seen = [(f, edges_of(pose(f), tip)) for f in frames]
        seen = [(f, e) for f, e in seen if e]
        if len(seen) < 2: continue
        random.shuffle(seen)
        for f, e in seen[:3]: marks.append({"frame": f, "edges": e})
        used += 1
    if used < 4: sys.exit("no tool position is seen in two keyframes")
    result["ports"].append({"name": port["name"], "shafts": marks})
json.dump(result, open(out, "w"), indent=1)
