#!/usr/bin/env bash
# Kill tests (issue 8): every stage that writes a result folder is SIGKILLed by RESECTAR_FAULT at
# each commit point; the case must then read as before or as after (each result folder complete;
# a folder swapped in is another inode than the one before), and the next command on the case
# finishes the commit and leaves no staging folder or journal behind.
#   kill_test.sh RESECTAR DEMO_CASE WORK_DIR   (DEMO_CASE: a case the whole pipeline ran on)
set -u
resectar=$1
demo=$2
work=$3
pass=0
fail=0
ok() { pass=$((pass + 1)); }
bad() { echo "FAIL $1"; fail=$((fail + 1)); }
marker() { stat -c %i "$1" 2>/dev/null || echo none; }
debris() { find "$1" -maxdepth 1 \( -name '.*.staging-*' -o -name '.resectar-commit-*' \) | head -1; }

# stage | command words after `resectar` (with CASE for the case) | result folders
kill_stage() {
  local stage=$1 folders=$2
  shift 2
  for point in before-commit mid-commit after-commit; do
    local c="$work/kill-$stage-$point"
    rm -rf "$c" && cp -r "$demo" "$c"
    declare -A before=()
    for f in $folders; do before[$f]=$(marker "$c/$f"); done
    local words=()
    for w in "$@"; do words+=("${w//CASE/$c}"); done
    RESECTAR_FAULT="$stage:$point" "$resectar" -q "${words[@]}" >"$c.log" 2>&1
    local rc=$?
    if [ $rc -eq 137 ] || [ $rc -eq $((128 + 9)) ]; then ok; else bad "$stage $point: exit $rc, not killed"; sed 's/^/    /' "$c.log" | tail -5; continue; fi
    # Old or new, each folder complete; before the journal, every folder is still the old one.
    local changed=0
    for f in $folders; do
      if [ ! -d "$c/$f" ]; then bad "$stage $point: $f/ is missing"; continue; fi
      [ "$(marker "$c/$f")" != "${before[$f]}" ] && changed=$((changed + 1))
    done
    if [ "$point" = before-commit ] && [ $changed -ne 0 ]; then bad "$stage $point: a folder changed before the commit"; else ok; fi
    # The next command on the case finishes what was interrupted.
    "$resectar" -q annotate --case "$c" >"$c.next.log" 2>&1
    changed=0
    for f in $folders; do [ "$(marker "$c/$f")" != "${before[$f]}" ] && changed=$((changed + 1)); done
    local n=$(echo $folders | wc -w)
    if [ "$point" = before-commit ]; then
      [ $changed -eq 0 ] && ok || bad "$stage $point: recovery changed a result"
    else
      [ $changed -eq "$n" ] && ok || bad "$stage $point: only $changed of $n folders are new after recovery"
    fi
    if [ -z "$(debris "$c")" ]; then ok; else bad "$stage $point: left $(debris "$c")"; fi
    # The result is usable: the model reads, the registration evaluates, the overlay has its video.
    case $stage in
      prepare) "$resectar" fem --rest "$c/model/fem.vtu" --deformed "$c/model/fem.vtu" >/dev/null 2>&1 && ok || bad "$stage $point: model/fem.vtu unreadable" ;;
      reconstruct) [ -s "$c/cloud/dense.ply" ] && [ -s "$c/keyframes/keyframes.json" ] && ok || bad "$stage $point: reconstruction incomplete" ;;
      register) python3 -c "import json; json.load(open('$c/registration/result.json'))" && ok || bad "$stage $point: registration/result.json" ;;
      overlay) [ -s "$c/overlay/rings.json" ] && ok || bad "$stage $point: overlay/rings.json missing" ;;
    esac
    rm -rf "$c" "$c.log" "$c.next.log"
  done
}

kill_stage prepare "model" prepare --case CASE
kill_stage register "registration" register --case CASE
kill_stage overlay "overlay" overlay --case CASE --every 150
kill_stage reconstruct "keyframes sfm cloud" reconstruct --case CASE

# phantom --out: the case appears whole or not at all.
for point in before-commit mid-commit after-commit; do
  p="$work/kill-phantom-$point"
  rm -rf "$p"
  RESECTAR_FAULT="phantom:$point" "$resectar" -q phantom --out "$p" --preop-only --deformation-model analytic >/dev/null 2>&1
  if [ "$point" = before-commit ]; then
    [ ! -e "$p" ] && ok || bad "phantom $point: $p exists"
    "$resectar" -q phantom --out "$p" --preop-only --deformation-model analytic >/dev/null 2>&1 && ok || bad "phantom $point: a new run into the same folder failed"
  fi
  if "$resectar" info "$p" >/dev/null 2>&1; then ok; else bad "phantom $point: the case does not read"; fi
  "$resectar" -q prepare --case "$p" >/dev/null 2>&1 && ok || bad "phantom $point: prepare on it failed"
  if [ -z "$(debris "$work")" ]; then ok; else bad "phantom $point: left $(debris "$work")"; fi
  rm -rf "$p"
done

# demo --out: the working copy appears whole or not at all, and a new demo replaces a killed one.
mkdir -p "$work/kill-static" && cp -r "$demo/preop" "$demo/calibration" "$demo/case.json" "$work/kill-static/"
python3 - "$work/kill-static/case.json" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))
for k in ("video", "ground_truth", "ports"):
    c.pop(k, None)
json.dump(c, open(sys.argv[1], "w"), indent=2)
PY
for point in before-commit mid-commit after-commit; do
  d="$work/kill-demo-$point"
  rm -rf "$d"
  RESECTAR_FAULT="demo:$point" "$resectar" -q demo --case "$work/kill-static" --out "$d" >/dev/null 2>&1
  if [ "$point" = before-commit ]; then
    [ ! -e "$d" ] && ok || bad "demo $point: $d exists"
  else
    [ -f "$d/case.json" ] && [ -f "$d/preop/organ.stl" ] && ok || bad "demo $point: the copy is incomplete"
  fi
  "$resectar" -q demo --case "$work/kill-static" --out "$d" --force >/dev/null 2>&1 && ok || bad "demo $point: a new demo over it failed"
  if [ -z "$(debris "$work")" ]; then ok; else bad "demo $point: left $(debris "$work")"; fi
  rm -rf "$d"
done

echo "kill tests: $pass passed, $fail failed"
[ $fail -eq 0 ]
