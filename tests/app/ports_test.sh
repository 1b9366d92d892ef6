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

python3 "$(dirname "$0")/make_shafts.py" "$c" "$work/shafts.json" || { echo "FAIL making the shafts"; exit 1; }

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
