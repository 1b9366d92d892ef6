#!/usr/bin/env bash
# `simulate-study` (issue 10) on one simulated kidney (fixed seed): the whole pipeline runs, the
# study file validates with `study`, every condition has its resections, and with the TRUE
# registration the TAV cut is centred on each tumour: its axis within 3 mm of the centroid and the
# tumour at most 3 mm outside the cone (10 dots inscribe the ring, 1 mm hands, a 5 mm margin; over
# 20 kidneys the worst were 2.1 mm and −2.4 mm). A non-empty --out is refused.
#   simulate_study_test.sh RESECTAR
set -u
resectar=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
pass=0
fail=0
ok() { pass=$((pass + 1)); }
bad() { echo "FAIL $*"; fail=$((fail + 1)); }
if "$resectar" -q simulate-study --out "$work/s" --cases 1 --seed 3 >"$work/log" 2>&1; then ok; else bad "simulate-study: $(tail -5 "$work/log")"; fi
cat "$work/log"
[ -f "$work/s/study.json" ] && [ -f "$work/s/resections.csv" ] && [ -f "$work/s/reports/study.json" ] && [ -f "$work/s/study_chart.png" ] \
  && ok || bad "outputs missing: $(ls "$work/s")"
[ ! -e "$work/s/kidney01/video" ] && ok || bad "the videos were kept without --keep-videos"
# The study file is a valid study of its cases.
if "$resectar" -q study --study "$work/s/study.json" --out "$work/again" >"$work/log2" 2>&1; then ok; else bad "study of the simulated study: $(cat "$work/log2")"; fi
python3 - "$work/s" <<'PY' && ok || bad "the resections"
import csv, json, sys
d = sys.argv[1]
rows = list(csv.DictReader(open(d + "/resections.csv")))
groups = {}
for r in rows: groups.setdefault(r["group"], []).append(r)
assert sorted(groups) == ["none", "tav", "tav_true", "tb", "tb_true"], sorted(groups)
assert all(len(v) == 2 for v in groups.values()), {k: len(v) for k, v in groups.items()}
for r in groups["tav_true"]:
    if r["outcome"] == "excluded": continue
    assert float(r["axis_miss_mm"]) < 3.0 and float(r["clearance_mm"]) > -3.0 and r["outcome"] != "miss", r
m = json.load(open(d + "/reports/simulate-study.json"))["metrics"]
for g in ["tav", "tb", "none", "tav_true", "tb_true"]:
    assert "negative_margin_rate_" + g in m, g
assert "fisher_p_tav_vs_tb" in m and "mcnemar_p_tav_vs_tb" in m
assert m["cases_failed"] == 0, m["cases"]
PY
mkdir -p "$work/full" && touch "$work/full/x"
if "$resectar" -q simulate-study --out "$work/full" --cases 1 >"$work/log" 2>&1; then bad "a non-empty --out accepted"
elif grep -q "is not an empty folder" "$work/log"; then ok; else bad "non-empty message: $(cat "$work/log")"; fi
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
