#!/usr/bin/env bash
# make test-slurm: the example sweep through SLURM, on a one-node cluster set up for the test.
#
# 1. Installs Debian's slurmctld, slurmd, slurm-client and munge if missing (as root), and starts
#    munged, slurmctld and slurmd with their state in a temporary directory (tests/slurm/cluster.sh).
# 2. Copies the workflow twice, as a fresh clone has it, with the example sweep
#    (config/sweeps/umax_dt.tsv) reduced to the combinations of ROWS, then runs `snakemake sweeps`
#    in one copy locally (--cores 2) and in the other through the SLURM executor (profiles/slurm).
# 3. Checks that every job of the SLURM run but the target went through SLURM: the executor's job
#    ids in its log are the cluster's finished jobs (the jobcomp record) of that run, all COMPLETED;
#    and that the two runs wrote the same files under results/ and reports/, byte for byte.
# 4. Stops the cluster, checks that none of its daemons runs any more and removes its state, also
#    when a step fails or the test is interrupted.  KEEP=1 keeps the state directory to look at.
#
# Needs .venv with requirements.lock and requirements-slurm.lock (the Makefile's test-slurm target).
set -euo pipefail

ROOT=$(cd "$(dirname "$0")/../.." && pwd)
BIN=$ROOT/.venv/bin
CLUSTER=$ROOT/tests/slurm/cluster.sh
ROWS=${ROWS:-"2 7"}  # data rows of the example sweep (1-based): Umax 0.6 N m at 5 ms, 0.8 N m at 2 ms

say() { echo "test-slurm: $*"; }
fail() { echo "test-slurm: FAILED: $*" >&2; exit 1; }

[ -x "$BIN/snakemake" ] || fail "no $BIN/snakemake: run make test-slurm (it builds .venv)"
"$BIN/python" -c "import snakemake_executor_plugin_slurm" 2>/dev/null \
  || fail "the SLURM executor plugin is not in .venv: $BIN/pip install -r requirements-slurm.lock"

# snakemake DIR LOG ARGS...: Snakemake in DIR, output to LOG, in the background so that a signal
# reaches the trap at once; the trap stops it (by its pid) before the cluster.
CHILD=
snakemake() {
  local dir=$1 log=$2 rc=0
  shift 2
  (cd "$dir" && exec "$BIN/snakemake" "$@") > "$log" 2>&1 &
  CHILD=$!
  wait "$CHILD" || rc=$?
  CHILD=
  return $rc
}

STATE=$(mktemp -d "${TMPDIR:-/tmp}/rest2rest-slurm.XXXXXX")
cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  if [ -n "$CHILD" ] && kill -0 "$CHILD" 2>/dev/null; then
    # SIGINT, as Ctrl-C: Snakemake stops its jobs (the SLURM executor cancels them); on SIGTERM it
    # would wait for every submitted job to finish.
    kill -INT "$CHILD"
    for _ in $(seq 120); do kill -0 "$CHILD" 2>/dev/null || break; sleep 0.5; done
    kill -KILL "$CHILD" 2>/dev/null || true
    wait "$CHILD" 2>/dev/null || true
  fi
  if ! "$CLUSTER" stop "$STATE"; then
    echo "test-slurm: FAILED: the cluster did not stop (state in $STATE)" >&2
    exit 1
  fi
  if [ "${KEEP:-0}" = 1 ]; then say "state kept in $STATE"; else rm -rf "$STATE"; fi
  exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT TERM

start=$(date +%s)
"$CLUSTER" install
"$CLUSTER" start "$STATE"
eval "$("$CLUSTER" env "$STATE")"
say "one-node cluster up ($(sinfo -h -o '%P %D node(s) %c CPUs %t'))"

# The two copies: the workflow files only, the example sweep reduced to ROWS (its shared settings kept).
table=config/sweeps/umax_dt.tsv
for run in local slurm; do
  mkdir "$STATE/$run"
  (cd "$ROOT" && cp -r Snakefile workflow config profiles data "$STATE/$run/")
  find "$STATE/$run/config/sweeps" -name '*.tsv' ! -name umax_dt.tsv -delete
  awk -v rows=" $ROWS " '/^#/ || !NF { next } !header { print; header = 1; next } { n++ } index(rows, " " n " ")' \
    "$ROOT/$table" > "$STATE/$run/$table"
done
combinations=$(($(wc -l < "$STATE/local/$table") - 1))
[ "$combinations" -ge 1 ] || fail "ROWS=$ROWS selects no row of $table"

t0=$(date +%s)
snakemake "$STATE/local" "$STATE/local.log" --cores 2 sweeps \
  || { tail -n 40 "$STATE/local.log" >&2; fail "the local run"; }
t1=$(date +%s)
say "local run: $combinations combinations in $((t1 - t0)) s"

snakemake "$STATE/slurm" "$STATE/slurm.log" --workflow-profile profiles/slurm --slurm-status-command squeue \
  --slurm-no-account --slurm-init-seconds-before-status-checks 2 sweeps \
  || { tail -n 40 "$STATE/slurm.log" >&2; fail "the SLURM run"; }
t2=$(date +%s)

# Every job but the local target rule went through SLURM, and finished there.
run_id=$(sed -n 's/^SLURM run ID: //p' "$STATE/slurm.log")
[ -n "$run_id" ] || fail "no SLURM run ID in the SLURM run's log: did it use the executor?"
ids=$(grep -o 'submitted with SLURM jobid [0-9]*' "$STATE/slurm.log" | awk '{print $NF}' | sort -n)
submitted=$(echo "$ids" | grep -c . || true)
total=$(awk '/^total/ {print $2; exit}' "$STATE/slurm.log")
local_jobs=$(grep -c '^localrule ' "$STATE/slurm.log" || true)
[ "$submitted" -gt 0 ] && [ "$submitted" -eq $((total - local_jobs)) ] \
  || fail "$submitted jobs submitted to SLURM, expected $total jobs less $local_jobs local ones"
record=$STATE/log/jobcomp.log
for id in $ids; do
  grep -q "^JobId=$id .*Name=$run_id JobState=COMPLETED " "$record" \
    || fail "SLURM job $id: no COMPLETED record of run $run_id in the cluster's job completion log"
done
finished=$(grep -c "Name=$run_id JobState=COMPLETED " "$record" || true)
[ "$finished" -eq "$submitted" ] || fail "the cluster finished $finished jobs of the run, the log submitted $submitted"
say "SLURM run: $submitted jobs through SLURM (job ids $(echo $ids | awk '{print $1 ".." $NF}'), all COMPLETED), $local_jobs local, $((t2 - t1)) s"

# The same artefacts, byte for byte.
listing() { (cd "$1" && find results reports -type f | LC_ALL=C sort | xargs sha256sum); }
listing "$STATE/local" > "$STATE/local.sha256"
listing "$STATE/slurm" > "$STATE/slurm.sha256"
if ! diff -u "$STATE/local.sha256" "$STATE/slurm.sha256" > "$STATE/artefacts.diff"; then
  head -n 40 "$STATE/artefacts.diff" >&2
  fail "the SLURM run's artefacts differ from the local run's"
fi
grep -q "results/sweeps/umax_dt/summary.parquet" "$STATE/local.sha256" || fail "no summary written"
say "$(wc -l < "$STATE/local.sha256") files under results/ and reports/ byte-identical to the local run's"
say "passed in $(($(date +%s) - start)) s"
