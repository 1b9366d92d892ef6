#!/usr/bin/env bash
# The bundled sample case is the default phantom's small files (`phantom --preop-only`); its
# videos and ground truth are regenerated from them by `demo`. Regenerating the small files must
# give the committed bytes, or the regenerated truth would not belong to them.
#
# The default phantom's truth is a CalculiX solve (issue 11); the sample commits its solution,
# phantom_fem.json, so that `demo` does not solve again. This test solves it again: every other
# file must be byte-identical, and the solution must agree with the committed one within
# 0.001 mm per displacement component (ccx runs single-threaded and repeated runs measured
# identical; the tolerance only allows another CPU's last bits, rounded to 0.1 µm).
set -eu
resectar=$1
committed=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
start=$(date +%s)
"$resectar" -q phantom --out "$work/kidney" --preop-only >/dev/null
echo "phantom --preop-only (the FEM solve included): $(( $(date +%s) - start )) s"
rm -rf "$work/kidney/logs" "$work/kidney/reports"
pass=0
fail=0
if diff -r -x phantom_fem.json "$committed" "$work/kidney"; then pass=$((pass + 1)); else
  echo "sample_cases/kidney differs from what \`resectar phantom --preop-only\` writes; regenerate it with"
  echo "  build/app/resectar phantom --out /tmp/k --preop-only && rm -rf /tmp/k/logs /tmp/k/reports && rm -rf sample_cases/kidney && cp -r /tmp/k sample_cases/kidney"
  fail=$((fail + 1))
fi
if python3 - "$committed/phantom_fem.json" "$work/kidney/phantom_fem.json" <<'PY'; then pass=$((pass + 1)); else fail=$((fail + 1)); fi
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
if a["phantom"] != b["phantom"]:
    print("FAIL phantom_fem.json was solved for other options:", a["phantom"], b["phantom"]); sys.exit(1)
def rows(j):
    out = list(j["organ_displacement_mm"])
    for t in j["tumour_displacement_mm"]:
        out += t
    return out
ra, rb = rows(a), rows(b)
if len(ra) != len(rb):
    print("FAIL phantom_fem.json: %d displacement values committed, %d solved" % (len(ra), len(rb))); sys.exit(1)
worst = max(abs(x - y) for x, y in zip(ra, rb))
print("phantom_fem.json re-solved: %d values, largest difference %.2e mm" % (len(ra), worst))
if worst > 1e-3:
    print("FAIL the re-solved FEM truth differs from the committed one by %.4f mm (> 0.001)" % worst); sys.exit(1)
for k in ("young_kpa", "poisson"):
    if abs(a["drawn"]["organ"][k] - b["drawn"]["organ"][k]) > 1e-9:
        print("FAIL drawn organ", k, a["drawn"]["organ"][k], b["drawn"]["organ"][k]); sys.exit(1)
PY
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
