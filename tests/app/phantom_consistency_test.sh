#!/usr/bin/env bash
# Issue 8: `phantom --seed 5` (the analytic defaults of then) failed its own consistency check — a correct truth pose
# whose frame's lit centre is not red enough (silhouette IoU 0.67). The check now compares the
# organ's outline; it must pass this valid case, and still fail a real mismatch: a truth pose
# rotated by 2° on one checked frame, named in the message.
#   phantom_consistency_test.sh RESECTAR
set -u
resectar=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
pass=0
fail=0
"$resectar" -q phantom --out "$work/seed5" --seed 5 --deformation-model analytic >/dev/null 2>&1 || { echo "FAIL phantom --seed 5"; exit 1; }
if "$resectar" -q evaluate --case "$work/seed5" --frames 24 >"$work/log" 2>&1; then pass=$((pass + 1)); else
  echo "FAIL the seed-5 phantom fails its own check:"; tail -5 "$work/log"; fail=$((fail + 1)); fi
python3 - "$work/seed5/reports/evaluate.json" <<'PY' && pass=$((pass + 1)) || fail=$((fail + 1))
import json, sys
m = json.load(open(sys.argv[1]))["metrics"]
o = m["truth_video_outline_px"]
if not (o["max"] <= 8.0):
    print("FAIL outline max", o); sys.exit(1)
PY
# A real mismatch: exploration frame 0's truth pose rotated by 2° about the camera's y axis.
cp -r "$work/seed5" "$work/wrong"
python3 - "$work/wrong/ground_truth/exploration_camera_from_scene.csv" <<'PY'
import math, sys
p = sys.argv[1]
lines = open(p).read().strip().split("\n")
v = lines[1].split(",")
R = [[float(v[2 + 3 * i + j]) for j in range(3)] for i in range(3)]
t = [float(x) for x in v[11:14]]
a = math.radians(2.0)
Ry = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
R2 = [[sum(Ry[i][k] * R[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
t2 = [sum(Ry[i][k] * t[k] for k in range(3)) for i in range(3)]
lines[1] = ",".join(v[:2] + ["%.10g" % R2[i][j] for i in range(3) for j in range(3)] + ["%.10g" % x for x in t2])
open(p, "w").write("\n".join(lines) + "\n")
PY
"$resectar" -q evaluate --case "$work/wrong" >"$work/log" 2>&1
rc=$?
if [ $rc -eq 1 ] && grep -qF "exploration frame 0 (" "$work/log"; then pass=$((pass + 1)); else
  echo "FAIL a 2° wrong truth pose was not caught (exit $rc):"; tail -3 "$work/log"; fail=$((fail + 1)); fi
echo "$pass passed, $fail failed"
[ $fail -eq 0 ]
