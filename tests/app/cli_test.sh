#!/usr/bin/env bash
# The `resectar` executable as a user meets it: help, usage errors, info on every supported
# format, options files, and the demo (which must never write into sample_cases/).
set -u
resectar=$1
source_dir=$2
make_files=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
pass=0
fail=0
check() {  # check NAME EXPECTED_RC COMMAND...   (stdout+stderr in $work/log)
  local name=$1 expected=$2
  shift 2
  "$@" >"$work/log" 2>&1
  local rc=$?
  if [ $rc -eq "$expected" ]; then pass=$((pass + 1)); else
    echo "FAIL $name: exit $rc, expected $expected"; sed 's/^/    /' "$work/log" | head -20
    fail=$((fail + 1)); return 1
  fi
}
contains() {  # contains NAME TEXT : the last check's output contains TEXT
  if grep -qF -- "$2" "$work/log"; then pass=$((pass + 1)); else
    echo "FAIL $1: output lacks '$2'"; sed 's/^/    /' "$work/log" | head -20
    fail=$((fail + 1))
  fi
}

check help 0 "$resectar" help && contains help-info "  info" && contains help-demo "  demo" && contains help-gui "  gui" \
  && contains help-fem "  fem" && contains help-prepare "  prepare" && contains help-phantom "  phantom" \
  && contains help-new-case "  new-case" && contains help-ports "  ports" && contains help-study "  study" && contains help-replay "  replay" && contains help-simulate-study "  simulate-study" && contains help-calibrate "  calibrate" && contains help-handeye "  handeye" && contains help-stereo "  stereo" && contains help-roi-track "  roi-track" && contains help-safety-volume "  safety-volume" && contains help-localize "  localize"
# Only working commands are listed.
if [ "$(grep -cE '^  [a-z-]+ ' "$work/log")" -eq 24 ]; then pass=$((pass + 1)); else
  echo "FAIL help lists other commands:"; cat "$work/log"; fail=$((fail + 1)); fi
check no-command 2 "$resectar"
check version 0 "$resectar" --version && contains version "resectar 0."
check info-help 0 "$resectar" info --help && contains info-help "--json"
check unknown-command 2 "$resectar" frobnicate
check unknown-option 2 "$resectar" info --frobnicate x
check missing-argument 2 "$resectar" info

"$make_files" "$work/files" || { echo "FAIL: resectar_make_test_files"; exit 1; }
for f in mesh.stl mesh_ascii.stl mesh.ply mesh.obj mesh.vtp mesh.vtk; do
  check "info-$f" 0 "$resectar" info "$work/files/$f" && contains "kind-$f" "surface mesh"
done
check info-closed 0 "$resectar" info "$work/files/mesh.stl" && contains closed "closed: true"
check info-space 0 "$resectar" info "$work/files/mesh.vtk" && contains space "space: LPS"
check info-open 0 "$resectar" info "$work/files/mesh_ascii.stl" && contains open "not closed"
check info-cloud 0 "$resectar" info "$work/files/cloud.ply" && contains cloud "point cloud"
for f in labels.nii labels.nii.gz labels.nrrd labels.mha; do
  check "info-$f" 0 "$resectar" info "$work/files/$f" && contains "kind-$f" "label volume"
done
check info-vtu 0 "$resectar" info "$work/files/fem.vtu" && contains vtu "tetrahedra: 1"
check info-msh 0 "$resectar" info "$work/files/fem.msh" && contains msh "tetrahedra: 1"
check info-yml 0 "$resectar" info "$work/files/camera.yml" && contains yml "camera calibration"
check info-xml 0 "$resectar" info "$work/files/stereo.xml" && contains xml "baseline_mm: 5"
check info-colmap-txt 0 "$resectar" info "$work/files/colmap_txt" && contains ctxt "COLMAP"
check info-colmap-bin 0 "$resectar" info "$work/files/colmap_bin/images.bin" && contains cbin "points3D: 1"
check info-video 0 "$resectar" info "$work/files/clip.avi" && contains video "frames: 10"
check info-json 0 "$resectar" info --json "$work/files/mesh.stl" && contains json '"kind": "surface mesh"'
check info-case 0 "$resectar" info "$source_dir/sample_cases/kidney" && contains case "stage_results"

# resectar fem: one tet of volume 1000/6 mm³ stretched 10 %: E11 = 0.105, E = 7 kPa, nu = 0.43
# -> W = (mu + lambda/2) E11² = 0.1098645, energy = 18.31075 kPa·mm³.
check fem 0 "$resectar" fem --rest "$work/files/fem.vtu" --deformed "$work/files/fem_stretched.vtu" \
  --out "$work/fem_out.vtu" --report "$work/fem_report.json" && contains fem-energy "StVK energy: 18.310"
if grep -qF '"energy_unit": "kPa·mm³"' "$work/fem_report.json" && grep -qF '"internal_force"' "$work/fem_report.json"; then
  pass=$((pass + 1)); else echo "FAIL fem report"; cat "$work/fem_report.json"; fail=$((fail + 1)); fi
check fem-out 0 "$resectar" info "$work/fem_out.vtu" && contains fem-out-data "internal_force"
# Material from cell data (E = 96, nu = 0.45): W = (33.1034 + 297.9310/2) E11² = 2.00731 -> 334.552.
check fem-material 0 "$resectar" fem --rest "$work/files/fem_material.vtu" --deformed "$work/files/fem_stretched.vtu" \
  && contains fem-material-energy "StVK energy: 334.55"
check fem-rest-is-zero 0 "$resectar" fem --rest "$work/files/fem.msh" --deformed "$work/files/fem.vtu" \
  && contains fem-zero "StVK energy: 0 "
check fem-not-tets 1 "$resectar" fem --rest "$work/files/fem.vtu" --deformed "$work/files/mesh.stl"
check fem-bad-poisson 1 "$resectar" fem --rest "$work/files/fem.vtu" --deformed "$work/files/fem.vtu" --poisson 0.5

# resectar prepare on a copy of the sample case; bad cases and options are refused.
cp -r "$source_dir/sample_cases/kidney" "$work/prep"
check prepare 0 "$resectar" prepare --case "$work/prep" && contains prepare-out "tets"
for f in model/model.json model/fem.vtu model/organ.vtp model/tumour_01.vtp model/margin_01.vtp reports/prepare.json; do
  if [ -f "$work/prep/$f" ]; then pass=$((pass + 1)); else echo "FAIL prepare: no $f"; fail=$((fail + 1)); fi
done
check prepare-fem 0 "$resectar" fem --rest "$work/prep/model/fem.vtu" --deformed "$work/prep/model/fem.vtu" \
  && contains prepare-fem-zero "StVK energy: 0 "
check prepare-bad-mesher 2 "$resectar" prepare --case "$work/prep" --mesher magic
# calibrate: a missing folder, an unknown pattern, a SciKit-Surgery folder without an image size;
# nothing written.
check calibrate-no-folder 1 "$resectar" calibrate --images "$work/nowhere" --pattern chessboard:9x6:10 --out "$work/cal/camera.yml" \
  && contains calibrate-no-folder-msg "nowhere: not a folder"
check calibrate-bad-pattern 1 "$resectar" calibrate --images "$work" --pattern circles:4x11:20 --out "$work/cal/camera.yml" \
  && contains calibrate-bad-pattern-msg "unknown pattern 'circles'"
check calibrate-no-source 1 "$resectar" calibrate --out "$work/cal/camera.yml" && contains calibrate-no-source-msg "--images DIR or --video FILE"
mkdir -p "$work/skcal"
printf '700 0 400\n0 700 300\n0 0 1\n' > "$work/skcal/calib.left.intrinsic.txt"
check calibrate-import-no-size 1 "$resectar" calibrate --import "$work/skcal" --out "$work/cal/camera.yml" && contains calibrate-import-no-size-msg "--image-size"
if [ ! -e "$work/cal/camera.yml" ]; then pass=$((pass + 1)); else echo "FAIL calibrate wrote camera.yml on failure"; fail=$((fail + 1)); fi
check calibrate-import 0 "$resectar" calibrate --import "$work/skcal" --image-size 800x600 --out "$work/cal/camera.yml" \
  && contains calibrate-import-msg "imported scikit-surgery calibration" && "$resectar" info "$work/cal/camera.yml" >"$work/log" 2>&1 \
  && contains calibrate-import-info "800"
# stereo: a rendered pair; a mono calibration, a missing image, a mask of another size and an
# existing output are refused by name, and nothing is replaced.
f="$work/files"
check stereo 0 "$resectar" stereo --left "$f/stereo_left.png" --right "$f/stereo_right.png" --calibration "$f/stereo_scene.yml" \
  --mask "$f/stereo_mask.png" --out "$work/stereo/cloud.ply" && contains stereo-valid "of the mask's pixels have a depth"
if [ -s "$work/stereo/cloud.ply" ] && [ -s "$work/stereo/depth.tiff" ] && [ -s "$work/stereo/depth.png" ] \
  && grep -qF '"valid_fraction"' "$work/stereo/reports/stereo.json"; then pass=$((pass + 1)); else
  echo "FAIL stereo outputs missing"; fail=$((fail + 1)); fi
check stereo-exists 1 "$resectar" stereo --left "$f/stereo_left.png" --right "$f/stereo_right.png" --calibration "$f/stereo_scene.yml" \
  --out "$work/stereo/cloud.ply" && contains stereo-exists-msg "exists; give --force"
check stereo-mono 1 "$resectar" stereo --left "$f/stereo_left.png" --right "$f/stereo_right.png" --calibration "$f/camera.yml" \
  --out "$work/stereo2/cloud.ply" && contains stereo-mono-msg "no right eye"
check stereo-no-image 1 "$resectar" stereo --left "$f/nowhere.png" --right "$f/stereo_right.png" --calibration "$f/stereo_scene.yml" \
  --out "$work/stereo2/cloud.ply" && contains stereo-no-image-msg "nowhere.png"
check stereo-mask-size 1 "$resectar" stereo --left "$f/stereo_left.png" --right "$f/stereo_right.png" --calibration "$f/stereo_scene.yml" \
  --mask "$f/stereo_mask_small.png" --out "$work/stereo2/cloud.ply" && contains stereo-mask-size-msg "the mask is 160x90"
check stereo-bad-range 1 "$resectar" stereo --left "$f/stereo_left.png" --right "$f/stereo_right.png" --calibration "$f/stereo_scene.yml" \
  --z-range 50 --out "$work/stereo2/cloud.ply" && contains stereo-bad-range-msg "--z-range: MIN,MAX"
if [ ! -e "$work/stereo2/cloud.ply" ]; then pass=$((pass + 1)); else echo "FAIL stereo wrote a cloud on failure"; fail=$((fail + 1)); fi
check prepare-no-case 1 "$resectar" prepare --case "$work/nowhere"
mkdir -p "$work/broken/preop" && cp "$work/prep/case.json" "$work/broken/" && cp -r "$work/prep/calibration" "$work/broken/"
head -c 3000 "$work/prep/preop/organ.stl" >"$work/broken/preop/organ.stl"
cp "$work/prep/preop/tumour_"*.stl "$work/broken/preop/"
check prepare-truncated 1 "$resectar" prepare --case "$work/broken" && contains prepare-truncated-msg "organ.stl"
if [ ! -e "$work/broken/model" ] && grep -qF '"status": "failed"' "$work/broken/reports/prepare.json"; then
  pass=$((pass + 1)); else echo "FAIL prepare wrote a model or no failed report"; fail=$((fail + 1)); fi

# resectar phantom: a small case, then info and prepare on it; a non-empty --out is refused.
check phantom 0 "$resectar" phantom --out "$work/phantom" --deformation-model analytic --width 320 --height 180 --exploration-s 3 --live-s 3 --fps 5 \
  && contains phantom-out "exploration"
check phantom-info 0 "$resectar" info "$work/phantom" && contains phantom-video "video.exploration"
check localize-no-keyframes 1 "$resectar" localize --case "$work/phantom" && contains localize-no-keyframes-msg "localize needs posed keyframes"
check localize-bad-colour 1 "$resectar" localize --case "$work/phantom" --colour purple && contains localize-bad-colour-msg "expected blue, green or hsv"
check reconstruct-direct-mono 1 "$resectar" reconstruct --case "$work/phantom" --poses direct \
  && contains reconstruct-direct-mono-msg "--poses direct needs a stereo exploration video"
check roi-track-mono 1 "$resectar" roi-track --case "$work/phantom" --point 160,90 --size 48 \
  && contains roi-track-mono-msg "roi-track needs a stereo calibration"
# roi-track on a small stereo phantom: it runs and writes roi/; a region leaving the image, a
# malformed point and a frame past the end are refused by name, and roi/ is left as it was.
check phantom-stereo 0 "$resectar" phantom --out "$work/sphantom" --stereo --deformation-model analytic --width 320 --height 180 \
  --exploration-s 2 --live-s 2 --fps 5
check phantom-motion-bad 2 "$resectar" phantom --out "$work/bad_motion" --stereo --motion wobble && contains phantom-motion-bad-msg "wobble"
check roi-track 0 "$resectar" roi-track --case "$work/sphantom" --point 140,60 --size 48 && contains roi-track-msg "frames from 0"
if [ -s "$work/sphantom/roi/track.csv" ] && [ -s "$work/sphantom/roi/grid.avi" ] && [ -s "$work/sphantom/roi/motion.png" ] \
  && grep -qF '"reference_poi_mm"' "$work/sphantom/roi/roi.json"; then pass=$((pass + 1)); else
  echo "FAIL roi-track outputs missing"; fail=$((fail + 1)); fi
cp "$work/sphantom/roi/track.csv" "$work/roi_before.csv"
check roi-track-edge 1 "$resectar" roi-track --case "$work/sphantom" --point 5,5 && contains roi-track-edge-msg "region around it leaves the 320×180 image"
check roi-track-point 1 "$resectar" roi-track --case "$work/sphantom" --point 5x5 && contains roi-track-point-msg "expected X,Y in pixels"
# new-case from a stereo laparoscope's files, the right eyes as their own videos: roi-track runs
# on the new case; a right eye with a mono calibration is refused by name.
sp="$work/sphantom"
check new-case-stereo 0 "$resectar" new-case --out "$work/stereo_mine" --organ "$sp/preop/organ.stl" \
  --calibration "$sp/calibration/camera.yml" --exploration "$sp/video/exploration.avi" \
  --exploration-right "$sp/video/exploration_right.avi" --live "$sp/video/live.avi" --live-right "$sp/video/live_right.avi"
check new-case-stereo-roi 0 "$resectar" roi-track --case "$work/stereo_mine" --point 140,60 --size 48 --max-frames 4 --no-video
check new-case-right-mono 1 "$resectar" new-case --out "$work/mono_right" --organ "$sp/preop/organ.stl" \
  --calibration "$work/phantom/calibration/camera.yml" --exploration "$work/phantom/video/exploration.avi" \
  --live "$work/phantom/video/live.avi" --live-right "$work/phantom/video/live.avi" \
  && contains new-case-right-mono-msg "a right-eye video needs a stereo calibration"
check roi-track-frame 1 "$resectar" roi-track --case "$work/sphantom" --point 140,60 --frame 99 && contains roi-track-frame-msg "--frame 99 is past the end"
if cmp -s "$work/roi_before.csv" "$work/sphantom/roi/track.csv"; then pass=$((pass + 1)); else
  echo "FAIL roi-track changed roi/ on a refused run"; fail=$((fail + 1)); fi
# safety-volume: refused on a mono case; on the stereo phantom with --simulate it writes safety/
# and evaluate scores it; no area, a missing area file and an area off the image are refused by
# name, and safety/ is left as it was.
check safety-mono 1 "$resectar" safety-volume --case "$work/phantom" --simulate \
  && contains safety-mono-msg "safety-volume needs a stereo calibration"
check safety 0 "$resectar" safety-volume --case "$work/sphantom" --simulate && contains safety-msg "reconstructions"
if [ -s "$work/sphantom/safety/track.csv" ] && [ -s "$work/sphantom/safety/overlay.avi" ] && [ -s "$work/sphantom/safety/area.json" ] \
  && grep -qF '"reconstructions"' "$work/sphantom/safety/safety.json" && grep -q "^0,0.0000,reference" "$work/sphantom/safety/track.csv"; then
  pass=$((pass + 1)); else echo "FAIL safety-volume outputs missing"; fail=$((fail + 1)); fi
check safety-eval 0 "$resectar" evaluate --case "$work/sphantom"
if grep -qF '"safety_precision"' "$work/sphantom/reports/evaluate.json"; then pass=$((pass + 1)); else
  echo "FAIL evaluate has no safety_precision"; fail=$((fail + 1)); fi
cp "$work/sphantom/safety/track.csv" "$work/safety_before.csv"
check safety-none 1 "$resectar" safety-volume --case "$work/sphantom" && contains safety-none-msg "give one of --area FILE and --simulate"
check safety-missing 1 "$resectar" safety-volume --case "$work/sphantom" --area "$work/no_area.json" && contains safety-missing-msg "no_area.json"
printf '{"frame": 0, "polygon": [[10, 10], [900, 10], [10, 90]]}' > "$work/area_off.json"
check safety-off 1 "$resectar" safety-volume --case "$work/sphantom" --area "$work/area_off.json" \
  && contains safety-off-msg "lies outside the 320×180 image"
if cmp -s "$work/safety_before.csv" "$work/sphantom/safety/track.csv"; then pass=$((pass + 1)); else
  echo "FAIL safety-volume changed safety/ on a refused run"; fail=$((fail + 1)); fi
# overlay --safety on the stereo phantom (not registered): the safety layer alone, both eyes.
check overlay-safety 0 "$resectar" overlay --case "$work/sphantom" --safety --frames 5 --no-video \
  && contains overlay-safety-msg "the safety layer in" && contains overlay-safety-eyes "(both eyes)"
if [ -s "$work/sphantom/overlay/frame_000005.png" ] && grep -qF '"eyes": 2' "$work/sphantom/reports/overlay.json"; then
  pass=$((pass + 1)); else echo "FAIL overlay --safety outputs"; fail=$((fail + 1)); fi
check phantom-again 1 "$resectar" phantom --out "$work/phantom"
# A pre-operative file edited after `phantom` wrote it: prepare warns that it is stale.
cp "$work/phantom/preop/tumour_01.stl" "$work/phantom/preop/tumour_01.bak"
printf 'x' >>"$work/phantom/preop/tumour_01.stl"
"$resectar" prepare --case "$work/phantom" >"$work/log" 2>&1
contains stale-warning "changed since \`phantom\` wrote it"
mv "$work/phantom/preop/tumour_01.bak" "$work/phantom/preop/tumour_01.stl"
check evaluate 0 "$resectar" evaluate --case "$work/phantom" && contains evaluate-consistent "consistent"
if grep -qF '"truth_video_silhouette_iou"' "$work/phantom/reports/evaluate.json"; then pass=$((pass + 1)); else
  echo "FAIL evaluate report"; fail=$((fail + 1)); fi
cp -r "$work/prep" "$work/nogt" && sed -i '/"ground_truth"/d' "$work/nogt/case.json"
check evaluate-no-truth 1 "$resectar" evaluate --case "$work/nogt" && contains evaluate-no-truth-msg "has no ground_truth"

# resectar annotate: simulated on the phantom's (hand-chosen) keyframes, validated, imported;
# a person's annotations are never replaced without --force, and bad files change nothing.
check annotate-sim 0 "$resectar" annotate --case "$work/phantom" --simulate --keyframes 0,4,8,12,14 \
  && contains annotate-sim-msg "initialisation pairs"
for f in contours.json init.json crop.json; do
  if [ -f "$work/phantom/annotations/$f" ]; then pass=$((pass + 1)); else echo "FAIL annotate: no $f"; fail=$((fail + 1)); fi
done
check annotate-check 0 "$resectar" annotate --case "$work/phantom" && contains annotate-check-msg "3 annotation file(s) valid"
check annotate-no-force 1 "$resectar" annotate --case "$work/phantom" --simulate --keyframes 0,4 \
  && contains annotate-no-force-msg "--force"
cp "$work/phantom/annotations/init.json" "$work/init_ok.json"
sed 's/"frame": 0/"frame": 999/' "$work/init_ok.json" >"$work/init_bad.json"
before_init=$(sha256sum <"$work/phantom/annotations/init.json")
check annotate-import-bad 1 "$resectar" annotate --case "$work/phantom" --init "$work/init_bad.json" --force \
  && contains annotate-import-bad-msg "init_bad.json" && contains annotate-import-bad-why "past the exploration video"
if [ "$before_init" = "$(sha256sum <"$work/phantom/annotations/init.json")" ]; then pass=$((pass + 1)); else
  echo "FAIL a refused import changed annotations/init.json"; fail=$((fail + 1)); fi
check annotate-import 0 "$resectar" annotate --case "$work/phantom" --init "$work/init_ok.json" --force \
  && contains annotate-import-msg "imported 1"
check annotate-no-truth 1 "$resectar" annotate --case "$work/nogt" --simulate --keyframes 0 \
  && contains annotate-no-truth-msg "phantoms only"
check phantom-bad 1 "$resectar" phantom --out "$work/phantom2" --tumours 7
# register needs a reconstruction: it says which command to run, and writes no registration.
check register-no-recon 1 "$resectar" register --case "$work/phantom" && contains register-no-recon-msg "run resectar reconstruct"
if [ ! -e "$work/phantom/registration" ]; then pass=$((pass + 1)); else echo "FAIL register wrote registration/"; fail=$((fail + 1)); fi
# track and overlay need a registration (and overlay the tracked poses): they say which command to run.
check track-no-registration 1 "$resectar" track --case "$work/phantom" && contains track-no-registration-msg "run resectar register"
if [ ! -e "$work/phantom/tracking" ]; then pass=$((pass + 1)); else echo "FAIL track wrote tracking/"; fail=$((fail + 1)); fi
check overlay-no-registration 1 "$resectar" overlay --case "$work/phantom" && contains overlay-no-registration-msg "run resectar"
check track-help 0 "$resectar" track --help && contains track-help-realtime "--realtime" && contains track-help-camera "--camera"
check track-video-and-camera 1 "$resectar" track --case "$work/phantom" --video x.avi --camera 0 \
  && contains track-video-and-camera-msg "--video and --camera exclude each other"
check register-help 0 "$resectar" register --help && contains register-help-terms "--terms" && contains register-help-rigid "--rigid"
check register-bad-terms 2 "$resectar" register --case "$work/phantom" --terms everything \
  && contains register-bad-terms-msg "--terms: must be one of both, points, contours"
# A value out of its declared range names the flag and the range (LastOptionFailure was stale once).
check evaluate-bad-frames 1 "$resectar" evaluate --case "$work/phantom" --frames 0 \
  && contains evaluate-bad-frames-msg "--frames: must be ≥ 1, got 0"
check prepare-bad-spacing 1 "$resectar" prepare --case "$work/phantom" --spacing 0 \
  && contains prepare-bad-spacing-msg "--spacing: must be in [0.5, 50] mm, got 0"

# Relative paths from another working directory, and paths with spaces (a relative --out was
# once resolved twice): every case command takes them as the user meant.
mkdir -p "$work/with space/sub"
cp -r "$source_dir/sample_cases/kidney" "$work/with space/my case"
cd "$work/with space/sub"
check rel-prepare 0 "$resectar" prepare --case "../my case" && contains rel-prepare-out "model in $work/with space/my case/model"
if [ -f "$work/with space/my case/model/model.json" ] && [ -f "$work/with space/my case/reports/prepare.json" ] \
   && python3 -c "import json,sys; r=json.load(open('$work/with space/my case/reports/prepare.json')); sys.exit(0 if r['inputs'] and all(not i['path'].startswith('/') and '..' not in i['path'] for i in r['inputs']+r['outputs']) else 1)"; then
  pass=$((pass + 1)); else echo "FAIL prepare with a relative case path: report or model"; fail=$((fail + 1)); fi
check rel-annotate-none 1 "$resectar" annotate --case "../my case" && contains rel-annotate-none-msg "no annotations to check"
cd "$work/with space"
check rel-phantom 0 "$resectar" phantom --out "new phantom" --preop-only --deformation-model analytic
if [ -f "$work/with space/new phantom/case.json" ] && [ -f "$work/with space/new phantom/reports/phantom.json" ]; then
  pass=$((pass + 1)); else echo "FAIL phantom with a relative --out"; fail=$((fail + 1)); fi
cd "$work"
check rel-fem 0 "$resectar" fem --rest "with space/my case/model/fem.vtu" --deformed "with space/my case/model/fem.vtu" \
  --report "with space/fem report.json"
if [ -f "$work/with space/fem report.json" ]; then pass=$((pass + 1)); else echo "FAIL fem --report with a relative path"; fail=$((fail + 1)); fi
cd "$source_dir"

# Options from a JSON file; the command line wins; unknown keys are refused.
echo '{"json": true}' >"$work/opts.json"
check options-file 0 "$resectar" info --options "$work/opts.json" "$work/files/mesh.stl" \
  && contains options-json '"kind": "surface mesh"'
echo '{"spacing": 3}' >"$work/bad_opts.json"
check options-unknown 2 "$resectar" info --options "$work/bad_opts.json" "$work/files/mesh.stl" \
  && contains options-unknown-msg "'spacing' is not an option of \`info\`"

# The demo works on a copy and never writes into sample_cases/.
hash_samples() { (cd "$source_dir/sample_cases" && find . -type f -print0 | sort -z | xargs -0 sha256sum); }
before=$(hash_samples)
# The first demo regenerates the sample's videos and ground truth (about 1.5 min) and runs the
# whole built pipeline; the others run on a case with only pre-operative files.
mkdir -p "$work/static" && cp -r "$work/prep/preop" "$work/prep/calibration" "$work/static/"
cat >"$work/static/case.json" <<'JSON'
{"schema_version": 1, "units": "mm", "name": "static", "organ_type": "kidney",
 "preop": {"organ": "preop/organ.stl", "space": "RAS",
           "tumours": [{"name": "T1", "surface": "preop/tumour_01.stl", "margin_mm": 5.0}]},
 "calibration": "calibration/camera.yml"}
JSON
check demo 0 "$resectar" demo --out "$work/demo" && contains demo-overlay "Overlay video:" \
  && contains demo-prepare "prepare"
for f in case.json reports/demo.json preop/organ.stl video/exploration.avi video/live.avi ground_truth/rings.json \
         reports/evaluate.json keyframes/keyframes.json cloud/dense.ply annotations/init.json \
         reports/register.json registration/result.json registration/organ.vtp registration/tumour_01.vtp \
         registration/fem.vtu registration/fem_rest.vtu registration/iterations.csv registration/rigid/result.json \
         cloud/organ.ply registration/rings.json tracking/poses.csv tracking/source.json reports/track.json \
         reports/overlay.json overlay/overlay.avi overlay/rings.json overlay/frame_000000.png overlay/frame_000150.png; do
  if [ -f "$work/demo/$f" ]; then pass=$((pass + 1)); else echo "FAIL demo: no $f"; fail=$((fail + 1)); fi
done
if ls "$work/demo/logs/"demo-*.log >/dev/null 2>&1; then pass=$((pass + 1)); else
  echo "FAIL demo: no log in logs/"; fail=$((fail + 1)); fi
for field in '"command": "demo"' '"status": "ok"' '"elapsed_s"' '"version"' '"options"' '"inputs"' '"sha256"' '"metrics"'; do
  if grep -qF "$field" "$work/demo/reports/demo.json"; then pass=$((pass + 1)); else
    echo "FAIL demo report lacks $field"; fail=$((fail + 1)); fi
done
if grep -qF '"status": "ok"' "$work/demo/reports/evaluate.json"; then pass=$((pass + 1)); else
  echo "FAIL demo: evaluate of the regenerated sample is not ok"; fail=$((fail + 1)); fi
if grep -qF '"keyframes_posed"' "$work/demo/reports/evaluate.json"; then pass=$((pass + 1)); else
  echo "FAIL demo: evaluate has no keyframes_posed"; fail=$((fail + 1)); fi
for key in '"tumour_tre_mm"' '"rigid_tumour_tre_mm"' '"surface_error_mm"' '"tracking_success_rate"' '"ring_error_mm"' \
           '"ring_error_px"' '"tracking_rotation_error_deg"' '"cut_ring_miss_T1_left_mm"'; do
  if grep -qF "$key" "$work/demo/reports/evaluate.json"; then pass=$((pass + 1)); else
    echo "FAIL demo: evaluate has no $key"; fail=$((fail + 1)); fi
done
if ls "$work/demo/registration/"check_*.png >/dev/null 2>&1; then pass=$((pass + 1)); else
  echo "FAIL demo: no registration check images"; fail=$((fail + 1)); fi
# The registered tumours in the keyframe cameras: within 6 mm of the truth on the sample (the
# measured median is about 3 mm; see the README), and the fragments were saved beside the strokes.
tre=$(python3 -c "import json; print(json.load(open('$work/demo/reports/evaluate.json'))['metrics']['tumour_tre_mm']['median'])")
if python3 -c "import sys; sys.exit(0 if $tre < 6.0 else 1)"; then pass=$((pass + 1)); else
  echo "FAIL demo: tumour error median $tre mm"; fail=$((fail + 1)); fi
if python3 -c "import json, sys; k = json.load(open('$work/demo/annotations/contours.json'))['keyframes']; sys.exit(0 if all(len(x['fragments']) > 0 for x in k) else 1)"; then pass=$((pass + 1)); else
  echo "FAIL demo: no contour fragments in annotations/contours.json"; fail=$((fail + 1)); fi
# Tracking on the sample (the CalculiX phantom since issue 11; measured 0.69 and 0.73 of the frames
# where the organ is visible tracked with confidence — COLMAP poses 10 of its 13 keyframes, and the
# close-ups after the organ comes back into view lack database views; the analytic sample gave
# 0.97): at least 60 %, no confident pose on a hidden organ and none wrong.
demo_tracking=$(python3 -c "
import json
m = json.load(open('$work/demo/reports/evaluate.json'))['metrics']
print('success %.3f, confident while hidden %.3f, pose wrong %.3f (ring shift max %.1f px), keyframes posed %d, tumour error median %.2f mm' % (
    m['tracking_success_rate'], m['tracking_confident_hidden_rate'], m['tracking_pose_wrong_rate'],
    m['tracking_ring_shift_px']['max'], m['keyframes_posed'], m['tumour_tre_mm']['median']))")
echo "demo tracking: $demo_tracking"
if python3 -c "
import json, sys
m = json.load(open('$work/demo/reports/evaluate.json'))['metrics']
sys.exit(0 if m['tracking_success_rate'] >= 0.6 and m['tracking_confident_hidden_rate'] == 0 and m['tracking_pose_wrong_rate'] == 0 else 1)"; then
  pass=$((pass + 1)); else echo "FAIL demo: tracking success or hidden rate: $demo_tracking"; fail=$((fail + 1)); fi
# poses.csv: a header and one row per live frame with a status.
if [ "$(head -1 "$work/demo/tracking/poses.csv" | cut -d, -f1-3)" = "frame,time_s,status" ] \
   && [ "$(tail -n +2 "$work/demo/tracking/poses.csv" | wc -l)" -eq 300 ]; then pass=$((pass + 1)); else
  echo "FAIL demo: tracking/poses.csv"; fail=$((fail + 1)); fi
# A bad overlay request changes nothing; a missing video is named.
before_ov=$(sha256sum <"$work/demo/overlay/overlay.avi")
check overlay-bad-frame 1 "$resectar" overlay --case "$work/demo" --frames 5000 && contains overlay-bad-frame-msg "past the end"
check overlay-bad-frames 2 "$resectar" overlay --case "$work/demo" --frames 1,x && contains overlay-bad-frames-msg '--frames: "x" is not a whole number'
check overlay-safety-none 1 "$resectar" overlay --case "$work/demo" --safety && contains overlay-safety-none-msg "safety/track.csv: missing"
if [ "$before_ov" = "$(sha256sum <"$work/demo/overlay/overlay.avi")" ]; then pass=$((pass + 1)); else
  echo "FAIL a refused overlay replaced overlay/overlay.avi"; fail=$((fail + 1)); fi
before_poses=$(sha256sum <"$work/demo/tracking/poses.csv")
check track-missing-video 1 "$resectar" track --case "$work/demo" --video "$work/nothing.avi" && contains track-missing-video-msg "nothing.avi"
printf 'not a video' >"$work/fake.avi"
check track-bad-video 1 "$resectar" track --case "$work/demo" --video "$work/fake.avi" && contains track-bad-video-msg "fake.avi"
if [ "$before_poses" = "$(sha256sum <"$work/demo/tracking/poses.csv")" ]; then pass=$((pass + 1)); else
  echo "FAIL a failed track replaced tracking/poses.csv"; fail=$((fail + 1)); fi
check overlay-frames 0 "$resectar" overlay --case "$work/demo" --frames 10,20 --no-video
if [ -f "$work/demo/overlay/frame_000020.png" ] && [ ! -e "$work/demo/overlay/overlay.avi" ]; then pass=$((pass + 1)); else
  echo "FAIL overlay --frames --no-video"; fail=$((fail + 1)); fi
# A registration that cannot succeed (a fixed scale 10× wrong) fails and keeps the earlier result.
before_reg=$(sha256sum <"$work/demo/registration/result.json")
check register-wrong-scale 1 "$resectar" register --case "$work/demo" --scale fixed --fixed-scale 150 \
  && contains register-wrong-scale-msg "registration/ unchanged"
if [ "$before_reg" = "$(sha256sum <"$work/demo/registration/result.json")" ]; then pass=$((pass + 1)); else
  echo "FAIL a failed registration replaced registration/result.json"; fail=$((fail + 1)); fi
if grep -qF '"status": "failed"' "$work/demo/reports/register.json"; then pass=$((pass + 1)); else
  echo "FAIL failed register report"; fail=$((fail + 1)); fi
# Kill tests on a copy of the demo's case: every stage that writes a result folder, at every
# commit point (RESECTAR_FAULT).
if bash "$(dirname "$0")/kill_test.sh" "$resectar" "$work/demo" "$work" >"$work/kill.log" 2>&1; then pass=$((pass + 1)); else
  echo "FAIL kill tests:"; sed 's/^/    /' "$work/kill.log" | tail -30; fail=$((fail + 1)); fi
"$resectar" -q demo --case "$work/static" --out "$work/demo-quiet" >"$work/quiet.out" 2>"$work/quiet.err"
if [ $? -eq 0 ] && [ ! -s "$work/quiet.err" ]; then pass=$((pass + 1)); else
  echo "FAIL --quiet still printed on stderr:"; head -5 "$work/quiet.err"; fail=$((fail + 1)); fi
check demo-again 1 "$resectar" demo --case "$work/static" --out "$work/demo" && contains demo-again "--force"
check demo-force 0 "$resectar" demo --case "$work/static" --out "$work/demo" --force
check demo-into-samples 1 "$resectar" demo --out "$source_dir/sample_cases/kidney/out"
mkdir -p "$work/other" && echo keep >"$work/other/file.txt"
check demo-nonempty 1 "$resectar" demo --out "$work/other" --force
if [ "$(cat "$work/other/file.txt")" = keep ]; then pass=$((pass + 1)); else
  echo "FAIL demo overwrote a user folder"; fail=$((fail + 1)); fi
after=$(hash_samples)
if [ "$before" = "$after" ] && [ ! -e "$source_dir/sample_cases/kidney/out" ]; then pass=$((pass + 1)); else
  echo "FAIL demo changed sample_cases/"; fail=$((fail + 1)); fi

echo "$pass passed, $fail failed"
[ $fail -eq 0 ]
