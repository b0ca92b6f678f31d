#!/usr/bin/env bash
# CI: an injection–recovery campaign on a real Slurm (issue 18). Installs Debian's slurm-wlm
# and munge where missing (apt-get, idempotent), starts a private single-node cluster in a
# temporary directory (its own munge key and socket, its own slurm.conf and ports; no
# systemd: munged, slurmctld and slurmd are started here and stopped by the trap), submits
# tests/fixtures/campaign-short.toml as a job array with `sinfonia campaign sbatch` (a merge
# job depending on it, --dependency=afterok), waits with a timeout, and compares the merged
# report and every injection's result with a one-process run, bit for bit.
#
# Needs root (apt-get, and slurmd launching the jobs); the binary is built here.
# Environment: SLURM_CI_TIMEOUT (seconds to wait for the jobs, default 900),
# SLURM_CI_SHARDS (array tasks, default 3), SLURM_CI_KEEP=1 (keep the temporary directory),
# SINFONIA_BIN (a built binary to use instead of `cargo build --release`).
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "ci-slurm: $*" >&2; }
die() { say "ERROR: $*"; exit 1; }

t_start=$(date +%s)
TIMEOUT=${SLURM_CI_TIMEOUT:-900}
SHARDS=${SLURM_CI_SHARDS:-3}
N=8
SEED=7
SPEC=tests/fixtures/campaign-short.toml

# slurmd and slurmctld run as root here (SlurmUser=root): the test needs root
[ "$(id -u)" -eq 0 ] || die "run as root (apt-get, and slurmd launching the jobs)"
SUDO=""
need=()
for c in slurmctld slurmd sbatch squeue sinfo scontrol munged; do
    command -v "$c" >/dev/null 2>&1 || need+=("$c")
done
if [ "${#need[@]}" -gt 0 ]; then
    say "missing ${need[*]}: installing slurm-wlm and munge (apt-get)"
    command -v apt-get >/dev/null || die "no apt-get: install slurm-wlm and munge by hand"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq slurm-wlm munge >/dev/null \
        || die "apt-get install slurm-wlm munge failed"
fi

if [ -n "${SINFONIA_BIN:-}" ]; then
    BIN=$SINFONIA_BIN
else
    cargo build --release --bin sinfonia
    BIN=$(pwd)/target/release/sinfonia
fi

work=$(mktemp -d "${TMPDIR:-/tmp}/sinfonia-ci-slurm.XXXXXX")
chmod 755 "$work"
pids=()
cleanup() {
    local rc=$?
    if [ -n "${SLURM_CONF:-}" ] && [ -f "${SLURM_CONF}" ]; then
        scancel --quiet -u "$(id -un)" 2>/dev/null || true
    fi
    # stop the daemons this script started (by their process ids), last started first
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        kill "${pids[$i]}" 2>/dev/null || true
    done
    for p in "${pids[@]}"; do
        for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$p" 2>/dev/null || true
    done
    if [ $rc -ne 0 ]; then
        for f in "$work"/log/*.log "$work"/campaign/slurm/*.out; do
            [ -f "$f" ] || continue
            say "--- $f (last lines)"
            tail -n 20 "$f" >&2 || true
        done
    fi
    if [ "${SLURM_CI_KEEP:-0}" = 1 ]; then
        say "kept $work"
    else
        rm -rf "$work"
    fi
    exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
mkdir -p "$work/key" "$work/munge" "$work/log" "$work/state" "$work/spool" "$work/run"

# munge: a fresh key (in a private directory), a private socket (in a traversable one)
dd if=/dev/urandom of="$work/key/munge.key" bs=1024 count=1 status=none
chmod 700 "$work/key"
chmod 400 "$work/key/munge.key"
chmod 755 "$work/munge"
sock="$work/munge/munge.socket"
munged --force --foreground --key-file="$work/key/munge.key" --socket="$sock" \
    --pid-file="$work/run/munged.pid" --log-file="$work/log/munged.log" \
    --seed-file="$work/key/munged.seed" >"$work/log/munged.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do [ -S "$sock" ] && break; sleep 0.1; done
[ -S "$sock" ] || die "munged did not create its socket $sock"

# slurm.conf: one node (this host), one partition, private ports, state in $work
host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(awk '/MemTotal/ {print int($2 / 1024 / 2)}' /proc/meminfo)
port=$((20000 + RANDOM % 20000))
cat >"$work/slurm.conf" <<EOF
ClusterName=sinfonia-ci
SlurmctldHost=$host
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$sock
CredType=cred/munge
MpiDefault=none
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/run/slurmctld.pid
SlurmdPidFile=$work/run/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MinJobAge=600
InactiveLimit=0
KillWait=5
Waittime=0
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$work/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" >"$work/log/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$work/log/slurmd.out" 2>&1 &
pids+=($!)

# wait for the node to be idle
state=""
for _ in $(seq 120); do
    state=$(sinfo -h -n "$host" -o '%t' 2>/dev/null | head -n 1 || true)
    [ "$state" = idle ] && break
    sleep 0.5
done
[ "$state" = idle ] || die "the node did not come up idle (sinfo state: '${state:-none}')"
say "single-node Slurm up ($host, $cpus CPUs, ${mem_mb} MB, port $port)"

# the campaign as a job array and a dependent merge job
t_jobs=$(date +%s)
"$BIN" campaign sbatch "$SPEC" --shards "$SHARDS" --injections "$N" --seed "$SEED" \
    --out "$work/campaign" --time 00:20:00 --mem 1G --partition ci >/dev/null
submitted=$(sh "$work/campaign/submit.sh")
say "$submitted"
array=$(echo "$submitted" | sed -n 's/^array job \([0-9]*\).*/\1/p')
merge=$(echo "$submitted" | sed -n 's/.*merge job \([0-9]*\).*/\1/p')
[ -n "$array" ] && [ -n "$merge" ] || die "could not read the job ids from: $submitted"
grep -q "afterok:$array" <(scontrol show job "$merge") || die "the merge job $merge does not depend on afterok:$array"

deadline=$(($(date +%s) + TIMEOUT))
while squeue -h -j "$array,$merge" 2>/dev/null | grep -q .; do
    [ "$(date +%s)" -lt "$deadline" ] || die "jobs not finished after ${TIMEOUT}s: $(squeue -h -j "$array,$merge")"
    sleep 2
done
mstate=$(scontrol show job "$merge" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | head -n 1)
[ "$mstate" = COMPLETED ] || die "merge job $merge ended $mstate"
bad=$(scontrol show job "$array" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | grep -vc COMPLETED || true)
[ "$bad" = 0 ] || die "$bad array task(s) did not complete"
t_done=$(date +%s)
say "array ($SHARDS tasks) and merge completed in $((t_done - t_jobs)) s"
[ -f "$work/campaign/merged.json" ] || die "the merge job wrote no merged.json"

# the same campaign in one process, and the comparison, bit for bit
"$BIN" campaign "$SPEC" --injections "$N" --seed "$SEED" --out "$work/one" >/dev/null
"$BIN" campaign merge "$work/one" >/dev/null
cmp "$work/one/merged.json" "$work/campaign/merged.json" \
    || die "merged.json differs between the Slurm array and the one-process run"
cmp "$work/one/pp.png" "$work/campaign/pp.png" || die "pp.png differs"
for f in "$work"/one/injections/*.json; do
    cmp "$f" "$work/campaign/injections/$(basename "$f")" || die "$(basename "$f") differs"
done
say "Slurm campaign ($N injections in $SHARDS array tasks + afterok merge) identical to the one-process run (merged.json, pp.png, $N result files)"
say "wall time $(($(date +%s) - t_start)) s"
