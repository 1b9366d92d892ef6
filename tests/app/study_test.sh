#!/usr/bin/env bash
# `resectar study` (issue 10): the paper's §3 outcomes over two copies of the sample case's
# manifest give 85.2 % / 41.9 % and p = 0.0010 in reports/study.json, study_table.csv and
# study_chart.png; a bad entry is named, exits 1 and writes no report.
#   study_test.sh RESECTAR SAMPLE_CASE
set -u
resectar=$1
sample=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
pass=0
fail=0
ok() { pass=$((pass + 1)); }
bad() { echo "FAIL $*"; fail=$((fail + 1)); }
s="$work/study"
mkdir -p "$s"
# 31 kidneys of two tumours: the cases need only their manifests for the study's checks.
for k in $(seq 1 31); do mkdir -p "$s/kidney$k" && cp "$sample/case.json" "$s/kidney$k/"; done
python3 - "$s/study.json" <<'PY' || { echo "FAIL writing the study"; exit 1; }
import json, sys
t = []; k = 0
def add(group, outcome, n, reason=None):
    global k
    for _ in range(n):
        e = {"case": "kidney%d" % (k // 2 + 1), "tumour": "T%d" % (k % 2 + 1), "group": group, "outcome": outcome}
        if reason: e["exclusion_reason"] = reason
        t.append(e); k += 1
add("AR", "negative", 23); add("AR", "contact", 4); add("AR", "excluded", 1, "conic section did not cut through")
add("non-AR", "negative", 13); add("non-AR", "contact", 14); add("non-AR", "miss", 4)
add("non-AR", "excluded", 2, "protocol not completed")
json.dump({"schema_version": 1, "tumours": t}, open(sys.argv[1], "w"), indent=1)
PY
# Run from another folder, with a relative path: the report goes beside the study file.
if (cd "$work" && "$resectar" study --study study/study.json >"$work/log" 2>&1); then ok; else bad "study: $(cat "$work/log")"; fi
grep -q "AR vs non-AR: two-tailed Fisher's exact p = 0.0010" "$work/log" && ok || bad "no p in: $(cat "$work/log")"
python3 - "$s/reports/study.json" <<'PY' && ok || bad "the report's metrics"
import json, sys
m = json.load(open(sys.argv[1]))["metrics"]
assert abs(m["negative_margin_rate_AR"] - 0.852) < 5e-4, m["negative_margin_rate_AR"]
assert abs(m["negative_margin_rate_non-AR"] - 0.419) < 5e-4, m["negative_margin_rate_non-AR"]
assert abs(m["fisher_p_AR_vs_non-AR"] - 0.0010) < 5e-5, m["fisher_p_AR_vs_non-AR"]
assert len(m["excluded"]) == 3 and m["excluded"][0]["reason"] == "conic section did not cut through"
PY
[ -s "$s/study_table.csv" ] && [ -s "$s/study_chart.png" ] && ok || bad "no table or chart"
# Bad entries: a tumour the case lacks, a duplicate, an unknown outcome; each named, no report.
for bad_entry in 'kidney1|T3|negative|has no tumour T3' 'kidney1|T1|negative|repeats case "kidney1" tumour T1' \
                 'kidney2|T2|clean|outcome "clean" is not'; do
  IFS='|' read -r kc kt ko want <<<"$bad_entry"
  mkdir -p "$work/b"
  rm -rf "$work/b/reports"
  ln -sfn "$s/kidney1" "$work/b/kidney1"
  ln -sfn "$s/kidney2" "$work/b/kidney2"
  printf '{"schema_version": 1, "tumours": [{"case": "kidney1", "tumour": "T1", "group": "AR", "outcome": "negative"},\n {"case": "%s", "tumour": "%s", "group": "AR", "outcome": "%s"}]}\n' \
    "$kc" "$kt" "$ko" >"$work/b/study.json"
  "$resectar" -q study --study "$work/b/study.json" --out "$work/b/out" >"$work/log" 2>&1
  rc=$?
  if [ "$rc" -ne 0 ] && grep -q "tumours\[1\]" "$work/log" && grep -qF "$want" "$work/log"; then ok; else bad "bad entry $kt/$ko: rc $rc: $(cat "$work/log")"; fi
  [ ! -e "$work/b/out/study_table.csv" ] && ok || bad "a failed study wrote its table"
done
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
