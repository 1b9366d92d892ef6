#!/usr/bin/env bash
# The README's first command, as a new user types it (issue 8): the part after
# `scripts/setup.sh && ` of the first line of the README's first code block, run from the
# repository root with its exact, relative arguments, against the build under test. A relative
# --out once resolved twice, unseen by tests that used absolute paths.
#   readme_test.sh SOURCE_DIR RESECTAR
set -u
source_dir=$1
resectar=$2
cd "$source_dir" || exit 1
block=$(awk '/^```/{n++; next} n==1' README.md)
first=$(echo "$block" | sed -n 1p)
second=$(echo "$block" | sed -n 2p)
if [ "$(echo "$block" | wc -l)" -ne 2 ]; then echo "FAIL the README's first code block is not the two set-up commands:"; echo "$block"; exit 1; fi
case "$first" in "scripts/setup.sh && "*) ;; *) echo "FAIL first command does not start with scripts/setup.sh &&: $first"; exit 1 ;; esac
case "$second" in "scripts/setup.sh && ctest "*) ;; *) echo "FAIL second command is not set-up + ctest: $second"; exit 1 ;; esac
cmd=${first#scripts/setup.sh && }
# The README names build/app/resectar; a build elsewhere (BUILD_DIR) stands in for it.
if [ "$(realpath -m build/app/resectar)" != "$(realpath -m "$resectar")" ]; then
  cmd="\"$resectar\"${cmd#build/app/resectar}"
fi
echo "running from $source_dir: $cmd"
eval "$cmd" >/tmp/readme_demo.$$.log 2>&1
rc=$?
tail -5 /tmp/readme_demo.$$.log
if [ $rc -ne 0 ]; then echo "FAIL the README's demo command exited $rc"; sed 's/^/    /' /tmp/readme_demo.$$.log | tail -30; rm -f /tmp/readme_demo.$$.log; exit 1; fi
rm -f /tmp/readme_demo.$$.log
out=$(echo "$cmd" | sed -n 's/.*--out \([^ ]*\).*/\1/p')
fails=0
for r in demo prepare reconstruct register track overlay evaluate; do
  if ! python3 -c "import json,sys; r=json.load(open('$out/reports/$r.json')); sys.exit(0 if r['status'] in ('ok','warning') else 1)" 2>/dev/null; then
    echo "FAIL $out/reports/$r.json is missing or not ok"; fails=$((fails + 1))
  fi
done
# Each report's elapsed_s is its own stage's time: together they fit in the demo's.
python3 - "$out" <<'PY' || fails=$((fails + 1))
import json, sys
out = sys.argv[1]
demo = json.load(open(f"{out}/reports/demo.json"))["elapsed_s"]
stages = [json.load(open(f"{out}/reports/{s}.json"))["elapsed_s"] for s in
          ("prepare", "reconstruct", "annotate", "register", "track", "overlay", "evaluate")]
if sum(stages) > demo + 1e-6:
    print(f"FAIL stage times {stages} add up to more than the demo's {demo} s")
    sys.exit(1)
PY
[ $fails -eq 0 ] && echo "README demo command: ok" && echo "1 passed, 0 failed"
[ $fails -eq 0 ]
