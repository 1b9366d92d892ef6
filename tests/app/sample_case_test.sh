#!/usr/bin/env bash
# The bundled sample case is made by project code: regenerating it must give the same bytes.
set -eu
generator=$1
committed=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$generator" "$work/kidney"
if diff -r "$committed" "$work/kidney"; then
  echo "1 passed, 0 failed"
else
  echo "sample_cases/kidney differs from what resectar_make_sample_case writes; regenerate it with"
  echo "  build/tests/resectar_make_sample_case sample_cases/kidney"
  echo "0 passed, 1 failed"
  exit 1
fi
