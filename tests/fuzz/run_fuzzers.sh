#!/usr/bin/env bash
# Runs every fuzz target for SECONDS each (default 600), JOBS at a time (default 2), seeded from
# the bad-input corpus and a folder of valid files.
# usage: [JOBS=n] tests/fuzz/run_fuzzers.sh BUILD_DIR [SECONDS] [SEED_DIR_OF_VALID_FILES]
set -u
build=$1
seconds=${2:-600}
valid=${3:-}
here=$(cd "$(dirname "$0")" && pwd)
bad="$here/../data/bad"
declare -A patterns=(
  [stl]="*.stl" [ply]="*.ply" [obj]="*.obj" [nifti]="*.nii *.nii.gz" [nrrd]="*.nrrd"
  [metaimage]="*.mha *.mhd" [colmap_bin]="colmap_*/*.bin" [gmsh]="*.msh" [annotations]="*.json")
run_one() {
  local t=$1
  local seeds="$build/seeds-$t"
  local found="$build/findings-$t"
  mkdir -p "$seeds" "$found"
  for pattern in ${patterns[$t]}; do
    for dir in "$bad" $valid; do
      (cd "$dir" 2>/dev/null && cp -f $pattern "$seeds/" 2>/dev/null) || true
    done
  done
  "$build/tests/fuzz/fuzz_$t" "$seeds" -max_total_time="$seconds" -rss_limit_mb=2048 \
      -timeout=10 -artifact_prefix="$found/" -print_final_stats=1 >"$build/fuzz-$t.log" 2>&1
  echo "fuzz_$t: exit $? $(grep -E 'stat::number_of_executed_units' "$build/fuzz-$t.log" | tail -1)" \
       "findings: $(ls "$found" | wc -l)"
}
targets=(stl ply obj nifti nrrd metaimage colmap_bin gmsh annotations)
jobs=${JOBS:-2}
for ((i = 0; i < ${#targets[@]}; i += jobs)); do
  for ((k = i; k < i + jobs && k < ${#targets[@]}; ++k)); do run_one "${targets[k]}" & done
  wait
done
