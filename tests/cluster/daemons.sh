# Shared by slurm-up.sh and slurm-down.sh (sourced; needs STATE): where each daemon of the
# one-node cluster records its pid, and whether that pid is still the daemon.

# pidfile NAME: where daemon NAME records its pid (munged insists on its own folders)
pidfile() {
  case $1 in munged) echo /run/munge/munged.pid ;; mariadbd) echo "$STATE/mysql-run/mariadbd.pid" ;;
    *) echo "$STATE/run/$1.pid" ;; esac
}
# alive NAME: the recorded pid of daemon NAME is a running process whose command is NAME
alive() {
  local pid
  pid=$(cat "$(pidfile "$1")" 2>/dev/null) || return 1
  [ -n "$pid" ] && [ -r "/proc/$pid/comm" ] && [ "$(cat "/proc/$pid/comm")" = "$1" ]
}
