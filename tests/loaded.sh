#!/usr/bin/env bash
# Run a command with HOGS (default 2) CPU hogs beside it, then stop them (`make test-loaded`):
# the suite must pass on a machine busy with other work.
set -u
hogs=()
trap 'kill "${hogs[@]}" 2>/dev/null' EXIT
for _ in $(seq "${HOGS:-2}"); do
  (while :; do :; done) &
  hogs+=($!)
done
echo "loaded.sh: ${#hogs[@]} CPU hogs beside: $*" >&2
"$@"
