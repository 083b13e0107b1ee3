#!/usr/bin/env bash
# Stops the one-node SLURM cluster that tests/cluster/slurm-up.sh started: first the jobs still
# in it (scancel), then each daemon by the PID it recorded (TERM, then KILL after 30 s), in the
# reverse order of starting. A daemon this script did not start (no pid file, or a pid that is
# now another program) is left alone. Packages, configuration and the accounting database stay,
# so the next slurm-up.sh takes seconds.  `--purge` also deletes the state folder (the job
# history in MariaDB and the controller's state) and the two configuration files it wrote.
set -euo pipefail

STATE=${WRINKLEPROC_SLURM_STATE:-/var/lib/wrinkleproc-slurm}
MARK="# written by wrinkleproc tests/cluster/slurm-up.sh"

say() { printf 'slurm-down: %s\n' "$*"; }
# shellcheck source=tests/cluster/daemons.sh
. "$(dirname "$0")/daemons.sh"
stop() {
  if ! alive "$1"; then rm -f "$(pidfile "$1")"; return 0; fi
  local pid; pid=$(cat "$(pidfile "$1")")
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 300); do [ -d "/proc/$pid" ] || break; sleep 0.1; done
  if [ -d "/proc/$pid" ]; then kill -KILL "$pid" 2>/dev/null || true; say "$1 (pid $pid) killed"; else say "$1 (pid $pid) stopped"; fi
  rm -f "$(pidfile "$1")"
}

[ "$(id -u)" = 0 ] || { echo "slurm-down: needs root" >&2; exit 77; }

# the jobs first: a job left running would outlive slurmd as an orphaned slurmstepd
if alive slurmctld && command -v squeue >/dev/null 2>&1; then
  jobs=$(squeue -h -o %A 2>/dev/null || true)
  if [ -n "$jobs" ]; then
    say "cancelling jobs $(echo $jobs)"
    scancel $jobs 2>/dev/null || true
    for _ in $(seq 300); do [ -z "$(squeue -h -o %A 2>/dev/null)" ] && break; sleep 0.1; done
  fi
fi
# slurmstepd processes of our node (children of our slurmd's spool): wait for them to finish
for _ in $(seq 100); do pgrep -x slurmstepd >/dev/null 2>&1 || break; sleep 0.1; done

for d in slurmd slurmctld slurmdbd mariadbd munged; do stop "$d"; done

if [ "${1:-}" = --purge ]; then
  for f in /etc/slurm/slurm.conf /etc/slurm/slurmdbd.conf; do
    [ -f "$f" ] && grep -qF "$MARK" "$f" && rm -f "$f"
  done
  rm -rf "$STATE"
  say "purged $STATE"
fi
