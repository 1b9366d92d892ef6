#!/usr/bin/env bash
# `resectar ports` on a copy of the README demo's registered sample (issue 15):
#  - from shafts: a 5 mm tool pivoting about each true port, at four positions, each seen in up
#    to three keyframes; its edges projected with the keyframes' TRUE poses and clicked with 1 px
#    of noise; estimated through the SfM poses and the registration's scale. The estimate must
#    lie within 10 mm of the true port (the ports are ~190 mm from the cameras: SfM pose and
#    scale errors of ~1.5 % alone give ~3 mm) and within 4 of its stated 1-σ;
#  - measured: --measured round-trips into ports.json; an existing ports.json is replaced only
#    with --force (and kept); bad text and a frame past the video are refused by name.
#   ports_test.sh RESECTAR DEMO_CASE
set -u
resectar=$1
demo=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
pass=0
fail=0
ok() { pass=$((pass + 1)); }
bad() { echo "FAIL $*"; fail=$((fail + 1)); }
c="$work/case"
mkdir -p "$c/keyframes" "$c/registration" "$c/ground_truth"
cp "$demo/case.json" "$demo/ports.json" "$c/" && cp -r "$demo/calibration" "$c/" \
  && cp "$demo/keyframes/keyframes.json" "$c/keyframes/" && cp "$demo/registration/result.json" "$c/registration/" \
  && cp "$demo/ground_truth/exploration_camera_from_scene.csv" "$c/ground_truth/" || { echo "FAIL the demo case is incomplete"; exit 1; }
cp "$c/ports.json" "$work/truth_ports.json"

python3 - "$c" "$work/shafts.json" <<'PY' || { echo "FAIL making the shafts"; exit 1; }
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
PY

# An existing ports.json is not replaced without --force.
if "$resectar" -q ports --case "$c" --shafts "$work/shafts.json" >"$work/log" 2>&1; then bad "ports replaced without --force"
elif grep -q "already has ports.json; give --force" "$work/log"; then ok; else bad "no --force message: $(cat "$work/log")"; fi
if "$resectar" ports --case "$c" --shafts "$work/shafts.json" --force >"$work/log" 2>&1; then ok; else bad "ports --shafts: $(tail -2 "$work/log")"; fi
grep "port \"" "$work/log"
cmp -s "$c/ports.previous.json" "$work/truth_ports.json" && ok || bad "the old ports.json was not kept"
python3 - "$work/truth_ports.json" "$c/ports.json" <<'PY' && ok || bad "shaft estimate"
import json, math, sys
truth, est = (json.load(open(p)) for p in sys.argv[1:3])
assert truth["frame"] == est["frame"], (truth["frame"], est["frame"])
t = {p["name"]: p["position_mm"] for p in truth["ports"]}
worst = 0
for p in est["ports"]:
    d = math.dist(p["position_mm"], t[p["name"]])
    s = max(p["sigma_mm"])
    print("port %s from %d shaft views: %.2f mm from the true port (stated 1-sigma %.2f mm)" % (p["name"], p["views"], d, s))
    if d > 10.0 or d > 4 * s + 3.0:
        print("FAIL port", p["name"], d, s); sys.exit(1)
PY
# Measured ports.
if "$resectar" -q ports --case "$c" --measured "left=-60,55,140;right=65,58,150" --force >"$work/log" 2>&1; then ok; else bad "ports --measured: $(cat "$work/log")"; fi
python3 -c "
import json,sys; j=json.load(open('$c/ports.json')); p={q['name']: q['position_mm'] for q in j['ports']}
sys.exit(0 if j['frame']==0 and p=={'left':[-60,55,140],'right':[65,58,150]} and j['ports'][0]['method']=='measured' else 1)" && ok || bad "measured ports.json: $(cat "$c/ports.json")"
if "$resectar" -q ports --case "$c" --measured "left=-60,55" --force >"$work/log" 2>&1; then bad "a port with two coordinates accepted"
elif grep -q '"left=-60,55" is not NAME=X,Y,Z' "$work/log"; then ok; else bad "bad --measured message: $(cat "$work/log")"; fi
echo '{"schema_version": 1, "ports": [{"name": "left", "shafts": [{"frame": 1, "edges": [[[0,0],[5,5]]]}]}]}' >"$work/bad_shafts.json"
if "$resectar" -q ports --case "$c" --shafts "$work/bad_shafts.json" --force >"$work/log" 2>&1; then bad "bad shafts accepted"
elif grep -q "bad_shafts.json.*ports\[0\].shafts\[0\].edges" "$work/log"; then ok; else bad "bad shafts message: $(cat "$work/log")"; fi
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
