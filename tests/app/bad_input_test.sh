#!/usr/bin/env bash
# The bad-input corpus (tests/data/bad, made by make_corpus.py): `resectar info` must reject
# every entry with exit code 1, exactly one line on stderr naming the entry, no crash (no
# signal), no hang (30 s guard) and no file written anywhere in the corpus.
set -u
resectar=$1
corpus=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -r "$corpus" "$work/bad"
cd "$work/bad"
snapshot() { find . -print0 | sort -z | xargs -0 -I{} sh -c 'if [ -f "{}" ]; then sha256sum "{}"; else echo "dir {}"; fi'; }
before=$(snapshot)
pass=0
fail=0
for entry in *; do
  [ "$entry" = make_corpus.py ] && continue
  timeout 30 "$resectar" info "$entry" >"$work/out" 2>"$work/err"
  rc=$?
  lines=$(wc -l <"$work/err")
  problem=""
  if [ $rc -eq 124 ]; then problem="hung (killed after 30 s)"
  elif [ $rc -ge 128 ]; then problem="crashed (signal $((rc - 128)))"
  elif [ $rc -ne 1 ]; then problem="exit code $rc, expected 1"
  elif [ "$lines" -ne 1 ]; then problem="$lines lines on stderr, expected 1"
  elif ! grep -qF "$entry" "$work/err"; then problem="message does not name the file"
  fi
  if [ -n "$problem" ]; then
    echo "FAIL $entry: $problem"
    sed 's/^/    /' "$work/err" | head -5
    fail=$((fail + 1))
  else
    echo "ok   $entry: $(cat "$work/err")"
    pass=$((pass + 1))
  fi
done
after=$(snapshot)
if [ "$before" != "$after" ]; then
  echo "FAIL: files were written or changed in the corpus:"
  diff <(echo "$before") <(echo "$after") | head -20
  fail=$((fail + 1))
else
  pass=$((pass + 1))
fi
echo "$pass passed, $fail failed"
[ $fail -eq 0 ]
