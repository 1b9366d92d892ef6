#!/usr/bin/env bash
# The bundled sample case is the default phantom's small files (`phantom --preop-only`); its
# videos and ground truth are regenerated from them by `demo`. Regenerating the small files must
# give the committed bytes, or the regenerated truth would not belong to them.
set -eu
resectar=$1
committed=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$resectar" -q phantom --out "$work/kidney" --preop-only >/dev/null
rm -rf "$work/kidney/logs" "$work/kidney/reports"
if diff -r "$committed" "$work/kidney"; then
  echo "1 passed, 0 failed"
else
  echo "sample_cases/kidney differs from what \`resectar phantom --preop-only\` writes; regenerate it with"
  echo "  build/app/resectar phantom --out /tmp/k --preop-only && rm -rf /tmp/k/logs /tmp/k/reports && rm -rf sample_cases/kidney && cp -r /tmp/k sample_cases/kidney"
  echo "0 passed, 1 failed"
  exit 1
fi
