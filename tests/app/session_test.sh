#!/usr/bin/env bash
# Session recording and replay (issue 10), on a copy of the README demo's registered sample:
#  - `track --record` writes sessions/<UTC>/ and `replay` re-renders every frame identical to
#    the one shown live (the fingerprints recorded per frame), and the same pixels as `overlay`;
#  - a recording killed with SIGKILL mid-run replays up to its last complete frame;
#  - a half-written last row is dropped with a warning; TB and none visualisations;
#  - a missing session, a changed video: named, non-zero exit, nothing written.
#   session_test.sh RESECTAR DEMO_CASE
set -u
resectar=$1
demo=$2
work=$(mktemp -d)
trap 'kill -9 $(jobs -p) 2>/dev/null; rm -rf "$work"' EXIT
pass=0
fail=0
ok() { pass=$((pass + 1)); }
bad() { echo "FAIL $*"; fail=$((fail + 1)); }
c="$work/case"
mkdir -p "$c"
for part in case.json ports.json calibration keyframes preop model cloud registration video; do
  cp -r "$demo/$part" "$c/" || { echo "FAIL the demo case is incomplete ($part)"; exit 1; }
done
metric() { python3 -c "import json,sys; print(json.load(open('$c/reports/$1.json'))['metrics']['$2'])"; }

# A complete recording of 60 frames, replayed as recorded.
if "$resectar" -q track --case "$c" --record --max-frames 60 --note "bench run" >"$work/log" 2>&1; then ok; else bad "track --record: $(cat "$work/log")"; fi
s=$(ls -d "$c"/sessions/* | head -1)
[ -f "$s/session.json" ] && [ -f "$s/frames.csv" ] && [ -f "$s/events.jsonl" ] && ok || bad "no session folder"
grep -q '"ended_utc"' "$s/session.json" && ok || bad "a finished session has no end"
[ "$(($(wc -l <"$s/frames.csv") - 1))" -eq 60 ] && ok || bad "frames.csv has $(wc -l <"$s/frames.csv") lines"
grep -q '"bench run"' "$s/events.jsonl" && ok || bad "the note is not an event"
if "$resectar" -q replay --session "$s" --frames 9,45 >"$work/log" 2>&1; then ok; else bad "replay: $(cat "$work/log")"; fi
[ "$(metric replay frames_identical)" = 60 ] && [ "$(metric replay frames_compared)" = 60 ] && ok \
  || bad "replay not identical: $(metric replay frames_identical) of $(metric replay frames_compared)"
[ -s "$s/replay/replay.avi" ] && [ -f "$s/replay/frame_000009.png" ] && [ -f "$s/replay/frame_000045.png" ] && ok || bad "no replay outputs"
# The same pixels as `overlay` composites from the same poses (PNG bytes compared).
"$resectar" -q overlay --case "$c" --frames 9,45 --no-video >/dev/null 2>&1
for f in 000009 000045; do cmp -s "$c/overlay/frame_$f.png" "$s/replay/frame_$f.png" && ok || bad "replay frame $f differs from overlay's"; done
# Other visualisations: the blended tumours only, nothing.
if "$resectar" -q replay --session "$s" --visualisation tb --out "$work/tb" --frames 45 --no-video >"$work/log" 2>&1; then ok; else bad "replay tb: $(cat "$work/log")"; fi
cmp -s "$work/tb/frame_000045.png" "$s/replay/frame_000045.png" && bad "tb replay is the recorded one" || ok
"$resectar" -q replay --session "$s" --visualisation none --out "$work/none" --frames 45 --no-video >/dev/null 2>&1 && ok || bad "replay none"

# Killed mid-run: paced at the video's rate, SIGKILL once 40 frames are on disk.
"$resectar" -q track --case "$c" --record --realtime >"$work/killed.log" 2>&1 &
pid=$!
k=""
for i in $(seq 1 600); do
  k=$(ls -dt "$c"/sessions/* | head -1)
  [ "$k" != "$s" ] && [ -f "$k/frames.csv" ] && [ "$(wc -l <"$k/frames.csv")" -gt 40 ] && break
  sleep 0.1
done
kill -9 "$pid"
wait "$pid" 2>/dev/null
[ -n "$k" ] && [ "$k" != "$s" ] && ok || bad "the killed run left no session"
grep -q '"ended_utc"' "$k/session.json" && bad "a killed session says it ended" || ok
rows=$(($(wc -l <"$k/frames.csv") - 1))
if "$resectar" -q replay --session "$k" >"$work/log" 2>&1; then ok; else bad "replay of the killed session: $(cat "$work/log")"; fi
grep -q "cut short" "$work/log" && ok || bad "the cut-short session is not reported: $(cat "$work/log")"
[ "$(metric replay frames_replayed)" = "$rows" ] && [ "$(metric replay frames_identical)" = "$rows" ] && ok \
  || bad "killed session: $(metric replay frames_identical) identical of $rows rows"
echo "killed after $rows frames: all replayed identical"
# A half-written last row (a crash inside write): dropped, named.
printf '999,66.6,' >>"$k/frames.csv"
if "$resectar" -q replay --session "$k" --no-video >"$work/log" 2>&1 && grep -q "incomplete and was dropped" "$work/log"; then ok
else bad "a partial row: $(cat "$work/log")"; fi

# Bad input.
if "$resectar" -q replay --session "$c/sessions/nothing" >"$work/log" 2>&1; then bad "a missing session replayed"
elif grep -q "session.json: is missing: not a recorded session" "$work/log"; then ok; else bad "missing session message: $(cat "$work/log")"; fi
sed -i 's/"sha256": "[0-9a-f]*"/"sha256": "0000"/' "$s/session.json"
rm -rf "$s/replay"
if "$resectar" -q replay --session "$s" >"$work/log" 2>&1; then bad "a changed video replayed"
elif grep -q "the video is not the one recorded" "$work/log" && [ ! -e "$s/replay" ]; then ok; else bad "changed video: $(cat "$work/log")"; fi
echo "$pass passed, $fail failed"
[ "$fail" -eq 0 ]
