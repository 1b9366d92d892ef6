#!/usr/bin/env bash
# The whole chain on a set of phantoms, for both deformation models (issue 11's table; not CI:
# about 5 minutes per FEM phantom and 3 per analytic one on 2 cores).
#
#   [KEEP_WORK=1] [ROWS="name ..."] tests/bench/phantom_table.sh RESECTAR OUT_DIR MODEL [SHARED_DATA]
#
# MODEL is fem or analytic. Each row: `resectar phantom` with the row's options, then
# `resectar demo --case` on it (info, prepare, reconstruct, annotate --simulate, register,
# track, overlay, evaluate). Writes OUT_DIR/MODEL.tsv, one line per phantom, with the tumour
# error (deformable vs rigid), surface error, scale error, tracking success and ring error as
# evaluate measures them; a failed row says which stage failed.
set -u
resectar=$(realpath "$1")
out=$2
model=$3
shared=${4:-}
mkdir -p "$out"
table="$out/$model.tsv"
rows=(
  "kidney-s1|--seed 1"
  "uterus-s1|--seed 1 --organ uterus"
  "kidney-s3|--seed 3"
  "kidney-s2|--seed 2"
  "kidney-s8-stereo|--seed 8 --stereo"
  "kidney-s4-tools0|--seed 4 --tools 0"
  "kidney-s5-tools2|--seed 5 --tools 2"
  "kidney-s6-soft|--seed 6 --young-min 5 --young-max 5"
  "kidney-s7-stiff|--seed 7 --young-min 15 --young-max 15"
)
if [ -n "$shared" ] && [ -f "$shared/openhelp-kidney/kidney.stl" ]; then
  rows+=("openhelp-s1|--seed 1 --organ $shared/openhelp-kidney/kidney.stl")
fi
printf "phantom\tmodel\ttumour_tre_mm\trigid_tumour_tre_mm\ttruth_rigid_fit_mm\tsurface_mm\trigid_surface_mm\tscale_error\ttracking_success\tring_error_mm\ttracking_pose_wrong\tsurface_disp_max_mm\ttumour_disp_mm\tseconds\n" >"$table"
for row in "${rows[@]}"; do
  name=${row%%|*}
  opts=${row#*|}
  if [ -n "${ROWS:-}" ] && [[ " $ROWS " != *" $name "* ]]; then continue; fi
  p="$out/$model-$name"
  rm -rf "$p" "$p-demo"
  start=$(date +%s)
  # shellcheck disable=SC2086
  if ! "$resectar" -q phantom --out "$p" --deformation-model "$model" $opts >"$p.log" 2>&1; then
    printf "%s\t%s\tphantom failed: %s\n" "$name" "$model" "$(tail -1 "$p.log")" >>"$table"
    continue
  fi
  "$resectar" demo --case "$p" --out "$p-demo" >>"$p.log" 2>&1
  secs=$(( $(date +%s) - start ))
  python3 - "$p-demo/reports/evaluate.json" "$name" "$model" "$secs" >>"$table" <<'PY'
import json, sys
path, name, model, secs = sys.argv[1:5]
try:
    m = json.load(open(path))["metrics"]
except Exception as e:
    print("%s\t%s\tno evaluate report (%s)" % (name, model, e)); sys.exit(0)
def med(k):
    v = m.get(k)
    if isinstance(v, dict): v = v.get("median")
    return "%.2f" % v if isinstance(v, (int, float)) else "-"
def num(k, f="%.3f"):
    v = m.get(k)
    return f % v if isinstance(v, (int, float)) else "-"
def mx(k):
    v = m.get(k)
    return "%.2f" % v["max"] if isinstance(v, dict) else "-"
print("\t".join([name, model, med("tumour_tre_mm"), med("rigid_tumour_tre_mm"), med("truth_rigid_fit_tumour_error_mm"),
                 med("surface_error_mm"), med("rigid_surface_error_mm"), num("registration_scale_error"),
                 num("tracking_success_rate", "%.2f"), med("ring_error_mm"), num("tracking_pose_wrong_rate", "%.2f"),
                 mx("truth_surface_displacement_mm"), med("truth_tumour_displacement_mm"), secs]))
PY
  # Keep the reports, drop the bulky working files (KEEP_WORK=1 keeps them, to re-register the
  # rows with other options).
  if [ -z "${KEEP_WORK:-}" ]; then
    rm -rf "$p-demo/sfm" "$p-demo/cloud" "$p-demo/video" "$p-demo/keyframes/images" "$p/video"
  fi
done
column -t -s $'\t' "$table"
