#!/usr/bin/env bash
# A one-node SLURM cluster on this Debian machine, for the SLURM test (tests/test_slurm.py) and
# for trying profiles/slurm by hand. Run as root:
#
#   bash tests/cluster/slurm-up.sh        # install (first time), configure, start; idempotent
#   bash tests/cluster/slurm-down.sh      # stop what this script started, by PID
#
# All from Debian packages: munge (authentication), MariaDB + slurmdbd (the accounting that
# `sacct` reads, which snakemake-executor-plugin-slurm uses for job states), slurmctld (the
# controller) and slurmd (this machine as the only compute node: its CPUs and its memory).
# Cluster `wrinkleproc`, partition `cpu`, account `figurines` (the names in profiles/slurm).
# Everything lives in $WRINKLEPROC_SLURM_STATE (default /var/lib/wrinkleproc-slurm): pid files,
# logs, controller state, the MariaDB data; plus /etc/slurm/slurm.conf and slurmdbd.conf, which
# it writes only when they are absent or were written by this script (a machine that already
# belongs to a cluster is left alone). Every address in the configuration is 127.0.0.1 (MariaDB
# listens there only; the SLURM daemons bind their ports 6817-6819 on all interfaces, as SLURM does).
#
# Exit 0: the cluster is up and a test job was accounted COMPLETED in sacct.
# Exit 77 (the "skip" of automake tests): this machine cannot have it (not root, no apt-get,
#         packages not installable, a foreign slurm.conf); the message says which.
# Any other code: it failed (1: installed but did not start; 2: bash itself, e.g. a syntax error).
set -euo pipefail

STATE=${WRINKLEPROC_SLURM_STATE:-/var/lib/wrinkleproc-slurm}
CLUSTER=wrinkleproc
PARTITION=cpu
ACCOUNT=figurines
DB_PORT=${WRINKLEPROC_SLURM_DB_PORT:-3307}   # not 3306: a machine's own MariaDB keeps its port
MARK="# written by wrinkleproc tests/cluster/slurm-up.sh"
ETC=/etc/slurm
PACKAGES=(munge slurmctld slurmd slurm-client slurmdbd mariadb-server)
T0=$(date +%s.%N)

say() { printf 'slurm-up: %s\n' "$*"; }
cannot() { printf 'slurm-up: cannot set up SLURM here: %s\n' "$*" >&2; exit 77; }
fail() {
  printf 'slurm-up: FAILED: %s\n' "$*" >&2
  for f in "$STATE"/log/*.log /var/log/munge/munged.log; do [ -f "$f" ] && { echo "--- tail $f" >&2; tail -n 15 "$f" >&2; }; done
  exit 1
}
# wait_for SECONDS WHAT COMMAND...: poll COMMAND every 0.2 s
wait_for() {
  local limit=$1 what=$2; shift 2
  local end=$(( $(date +%s) + limit ))
  until "$@" >/dev/null 2>&1; do
    [ "$(date +%s)" -lt "$end" ] || fail "$what did not happen within ${limit} s"
    sleep 0.2
  done
}
# shellcheck source=tests/cluster/daemons.sh
. "$(dirname "$0")/daemons.sh"
# stop NAME: TERM the recorded pid, wait, then KILL (used when a configuration changed)
stop() {
  alive "$1" || return 0
  local pid; pid=$(cat "$(pidfile "$1")")
  kill -TERM "$pid" 2>/dev/null || true
  for _ in $(seq 100); do [ -d "/proc/$pid" ] || break; sleep 0.1; done
  [ -d "/proc/$pid" ] && kill -KILL "$pid" 2>/dev/null || true
  rm -f "$(pidfile "$1")"
}
# put FILE MODE OWNER: write stdin to FILE when the content differs; return 0 when it changed
put() {
  local tmp; tmp=$(mktemp)
  cat > "$tmp"
  if [ -f "$1" ] && cmp -s "$tmp" "$1"; then rm -f "$tmp"; return 1; fi
  install -m "$2" -o "$3" -g "$3" "$tmp" "$1"; rm -f "$tmp"; return 0
}

# ---- 1. can this machine have it? ---------------------------------------------------------------
[ "$(id -u)" = 0 ] || cannot "needs root (it installs Debian packages and starts daemons); this is uid $(id -u)"
command -v apt-get >/dev/null 2>&1 || cannot "needs a Debian machine with apt-get"
for f in "$ETC/slurm.conf" "$ETC/slurmdbd.conf"; do
  if [ -e "$f" ] && ! grep -qF "$MARK" "$f"; then
    cannot "$f exists and was not written by this script: this machine belongs to another cluster; it is left alone"
  fi
done

# ---- 2. packages ---------------------------------------------------------------------------------
missing=()
for exe in munged slurmctld slurmd slurmdbd sbatch sacct sacctmgr mariadbd mariadb-install-db; do
  command -v "$exe" >/dev/null 2>&1 || missing+=("$exe")
done
if [ ${#missing[@]} -gt 0 ]; then
  say "installing ${PACKAGES[*]} (missing: ${missing[*]})"
  # no daemon may start from a package's postinst: this script starts them, and knows their PIDs
  policy_added=
  if [ ! -e /usr/sbin/policy-rc.d ]; then
    printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d; chmod 755 /usr/sbin/policy-rc.d; policy_added=1
  fi
  ok=1
  apt-get update -qq >/dev/null 2>&1 || true
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" \
    >"${TMPDIR:-/tmp}/slurm-up-apt.log" 2>&1 || ok=
  [ -n "$policy_added" ] && rm -f /usr/sbin/policy-rc.d
  [ -n "$ok" ] || { tail -n 20 "${TMPDIR:-/tmp}/slurm-up-apt.log" >&2; cannot "apt-get install ${PACKAGES[*]} failed"; }
fi
T_INSTALLED=$(date +%s.%N)

install -d -m 755 "$STATE" "$STATE/run"
install -d -m 755 -o slurm -g slurm "$STATE/log"
install -d -m 755 -o mysql -g mysql "$STATE/mysql-run"
install -d -m 750 -o slurm -g slurm "$STATE/ctld"
install -d -m 755 "$STATE/spool"
install -d -m 750 -o mysql -g mysql "$STATE/mysql"

# ---- 3. munge: the credential every SLURM message carries ---------------------------------------
if [ ! -s /etc/munge/munge.key ]; then
  (umask 077; mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null \
     || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none)
  chown munge:munge /etc/munge/munge.key; chmod 400 /etc/munge/munge.key
fi
install -d -m 755 -o munge -g munge /run/munge /var/log/munge /var/lib/munge
if ! alive munged && ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
  runuser -u munge -- munged --pid-file="$(pidfile munged)" || fail "munged did not start"
  wait_for 20 "munged answering" sh -c 'munge -n | unmunge'
  say "munged started (pid $(cat "$(pidfile munged)"))"
fi

# ---- 4. MariaDB for slurmdbd: its own data folder, loopback port $DB_PORT, no unix-socket clash --
if [ ! -d "$STATE/mysql/mysql" ]; then
  mariadb-install-db --user=mysql --datadir="$STATE/mysql" --auth-root-authentication-method=socket \
    --skip-test-db >"$STATE/log/mariadb-install.log" 2>&1 || fail "mariadb-install-db failed"
fi
DB_SOCK="$STATE/mysql-run/mariadb.sock"
if ! alive mariadbd; then
  setsid mariadbd --no-defaults --user=mysql --datadir="$STATE/mysql" --socket="$DB_SOCK" \
    --pid-file="$(pidfile mariadbd)" --bind-address=127.0.0.1 --port="$DB_PORT" \
    --log-error="$STATE/log/mariadb.log" --innodb-buffer-pool-size=32M --performance-schema=OFF \
    --skip-name-resolve </dev/null >/dev/null 2>&1 &
  wait_for 60 "MariaDB answering on $DB_SOCK" mariadb-admin --socket="$DB_SOCK" ping
  wait_for 10 "MariaDB pid file" alive mariadbd
  say "mariadbd started (pid $(cat "$(pidfile mariadbd)"))"
fi
if [ ! -s "$STATE/dbpass" ]; then
  (umask 077; od -An -N16 -tx1 /dev/urandom | tr -d ' \n' > "$STATE/dbpass")
fi
DBPASS=$(cat "$STATE/dbpass")
mariadb --socket="$DB_SOCK" -u root <<SQL || fail "creating the slurm database user failed"
CREATE DATABASE IF NOT EXISTS slurm_acct_db;
CREATE USER IF NOT EXISTS 'slurm'@'127.0.0.1' IDENTIFIED BY '$DBPASS';
ALTER USER 'slurm'@'127.0.0.1' IDENTIFIED BY '$DBPASS';
GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';
SQL

# ---- 5. configuration ----------------------------------------------------------------------------
HOST=$(hostname -s)
NODE_LINE=$(slurmd -C 2>/dev/null | head -n 1)
CPUS=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$NODE_LINE"); CPUS=${CPUS:-$(nproc)}
MEM=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$NODE_LINE")
MEM=${MEM:-$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 ))}
install -d -m 755 "$ETC"
conf_changed=
put "$ETC/slurm.conf" 644 root <<CONF && conf_changed=1 || true
$MARK
# One node: this machine ($CPUS CPUs, $MEM MB as \`slurmd -C\` reports), one partition, accounting
# in slurmdbd. No cgroups (containers and CI machines often have none): processes are tracked by
# parentage, memory per job is accounted (sacct MaxRSS) and scheduled, but not enforced.
ClusterName=$CLUSTER
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=slurm
AuthType=auth/munge
SlurmctldPidFile=$STATE/run/slurmctld.pid
SlurmdPidFile=$STATE/run/slurmd.pid
SlurmctldLogFile=$STATE/log/slurmctld.log
SlurmdLogFile=$STATE/log/slurmd.log
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
SchedulerType=sched/backfill
DefMemPerCPU=1000
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=task=2
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=127.0.0.1
AccountingStorageEnforce=associations,limits
JobCompType=jobcomp/none
# the executor plugin writes rule and wildcards (the customer) into the job comment: keep it in sacct
AccountingStoreFlags=job_comment
MinJobAge=300
KillWait=5
ReturnToService=1
SlurmdTimeout=120
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=$PARTITION Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
dbd_changed=
put "$ETC/slurmdbd.conf" 600 slurm <<CONF && dbd_changed=1 || true
$MARK
AuthType=auth/munge
DbdHost=localhost
DbdAddr=127.0.0.1
SlurmUser=slurm
PidFile=$STATE/run/slurmdbd.pid
LogFile=$STATE/log/slurmdbd.log
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$DB_PORT
StorageUser=slurm
StoragePass=$DBPASS
StorageLoc=slurm_acct_db
CONF

# ---- 6. slurmdbd, the cluster and its account -----------------------------------------------------
[ -n "$dbd_changed" ] && stop slurmdbd
if ! alive slurmdbd; then
  slurmdbd || fail "slurmdbd did not start"
  wait_for 10 "slurmdbd pid file" alive slurmdbd
  say "slurmdbd started (pid $(cat "$STATE/run/slurmdbd.pid"))"
fi
wait_for 60 "slurmdbd answering sacctmgr" sacctmgr -n list cluster
sacctmgr -n -P list cluster format=cluster | grep -qx "$CLUSTER" || sacctmgr -i add cluster "$CLUSTER" >/dev/null
sacctmgr -n -P list account format=account | grep -qx "$ACCOUNT" \
  || sacctmgr -i add account "$ACCOUNT" cluster="$CLUSTER" description="figurine shop" organization=wrinkleproc >/dev/null
users=(root)
[ -n "${SUDO_USER:-}" ] && [ "$SUDO_USER" != root ] && users+=("$SUDO_USER")
for u in "${users[@]}"; do
  sacctmgr -n -P list assoc cluster="$CLUSTER" user="$u" account="$ACCOUNT" format=user | grep -qx "$u" \
    || sacctmgr -i add user "$u" account="$ACCOUNT" cluster="$CLUSTER" >/dev/null
done

# ---- 7. slurmctld and slurmd ----------------------------------------------------------------------
if [ -n "$conf_changed" ]; then stop slurmd; stop slurmctld; fi
if ! alive slurmctld; then
  slurmctld || fail "slurmctld did not start"
  wait_for 10 "slurmctld pid file" alive slurmctld
  say "slurmctld started (pid $(cat "$STATE/run/slurmctld.pid"))"
fi
wait_for 60 "slurmctld answering" scontrol ping
if ! alive slurmd; then
  slurmd -N "$HOST" || fail "slurmd did not start"
  wait_for 10 "slurmd pid file" alive slurmd
  say "slurmd started (pid $(cat "$STATE/run/slurmd.pid"))"
fi
node_ok() { sinfo -h -n "$HOST" -o %T | grep -Eq '^(idle|mixed|allocated|completing)'; }
wait_for 60 "node $HOST idle" node_ok
T_DAEMONS=$(date +%s.%N)

# ---- 8. proof: one job runs and sacct reports it COMPLETED ----------------------------------------
jid=$(sbatch --parsable -A "$ACCOUNT" -p "$PARTITION" -t 1 --mem 10 -J slurm-up-check \
        -o /dev/null --wrap true) || fail "the test job was not accepted"
completed() { sacct -n -X -P -j "$jid" -o JobName,State | grep -qx 'slurm-up-check|COMPLETED'; }
wait_for 60 "sacct reporting job $jid COMPLETED" completed
T1=$(date +%s.%N)
say "$(sinfo -h -o 'partition %P: node %N %T, %c CPUs, %m MB')"
say "$(sacct -n -X -P -j "$jid" -o JobID,JobName,Account,Partition,State | tr '|' ' ')"
say "$(slurmctld -V) ($(dpkg-query -W -f '${Version}' slurmctld)), munge $(dpkg-query -W -f '${Version}' munge), MariaDB $(dpkg-query -W -f '${Version}' mariadb-server)"
awk -v a="$T0" -v b="$T_INSTALLED" -v c="$T_DAEMONS" -v d="$T1" 'BEGIN {
  printf "slurm-up: up in %.1f s (packages %.1f s, daemons %.1f s, test job %.1f s)\n", d - a, b - a, c - b, d - c }'
