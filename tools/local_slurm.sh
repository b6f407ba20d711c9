#!/usr/bin/env bash
# A real one-node Slurm 22.05 cluster on this machine, from Debian's packages, for tests (not for production).
#   tools/local_slurm.sh start    install what is missing (apt), write the config, start the daemons, wait until up
#   tools/local_slurm.sh stop     cancel leftover jobs, stop the daemons started by `start`; no error if stopped
#   tools/local_slurm.sh status   which daemons run, and sinfo; exit 0 if the cluster is up, 3 if not
# Daemons: munged, mariadbd (private datadir), slurmdbd, slurmctld, slurmd; all as root.
# State, spool, logs, sockets and pid files: $MINDMAP_SLURM_DIR (default /var/tmp/mindmap-slurm).
# Configs: /etc/slurm/slurm.conf and /etc/slurm/slurmdbd.conf (the default path, so every shell's tools find
# them), copies in $MINDMAP_SLURM_DIR/etc. See docs/platform.md#a-real-slurm-for-testing.
set -euo pipefail

DIR=${MINDMAP_SLURM_DIR:-/var/tmp/mindmap-slurm}
CLUSTER=mindmap
PARTITION=debug
DB_PORT=${MINDMAP_SLURM_DB_PORT:-13306} # not 3306: a system MariaDB may own that one
ETC_SLURM=/etc/slurm
export SLURM_CONF=$ETC_SLURM/slurm.conf # the daemons and our own client calls read the file we write
PACKAGES=(slurm-wlm slurmctld slurmd slurm-client slurmdbd slurm-wlm-mysql-plugin munge
    mariadb-server-core mariadb-client-core)
DAEMONS=(munged mariadbd slurmdbd slurmctld slurmd) # in start order
MARK="# written by tools/local_slurm.sh"

log() { echo "local_slurm: $*" >&2; }
die() {
    log "ERROR: $*"
    exit 1
}
now_ms() { date +%s%3N; }
secs_since() { awk -v a="$1" -v b="$(now_ms)" 'BEGIN { printf "%.1f", (b - a) / 1000 }'; }

need_root() {
    [ "$(id -u)" -eq 0 ] || die "needs root (it installs packages and writes /etc/slurm); run it with sudo or as root"
}

pidfile() { echo "$DIR/run/$1.pid"; }

# A killed daemon can linger as a zombie until init reaps it (a container's init may be slow at that).
pid_alive() {
    local stat
    stat=$(cat "/proc/$1/stat" 2>/dev/null) || return 1
    [[ "${stat##*) }" != Z* ]]
}

# A pid file counts only if its process still has the daemon's name: pids of a past machine run get reused.
daemon_pid() {
    local f pid
    f=$(pidfile "$1")
    [ -s "$f" ] || return 1
    pid=$(tr -dc '0-9' <"$f" 2>/dev/null) || return 1
    [ -n "$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$1" ] && pid_alive "$pid" || return 1
    echo "$pid"
}
running() { daemon_pid "$1" >/dev/null; }

# Polls "$@" every 0.2 s up to $2 seconds; on timeout dies showing the end of the daemon's log.
wait_for() {
    local what=$1 timeout=$2 logfile=$3
    shift 3
    local deadline=$(($(now_ms) + timeout * 1000))
    until "$@" >/dev/null 2>&1; do
        if [ "$(now_ms)" -gt "$deadline" ]; then
            [ -f "$logfile" ] && tail -n 25 "$logfile" >&2
            die "$what: not ready after ${timeout} s (log: $logfile)"
        fi
        sleep 0.2
    done
}

# ---------------------------------------------------------------------------------------------------- install

missing_packages() {
    local p
    for p in "${PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}\n' "$p" 2>/dev/null | grep -q '^install ok installed$' || echo "$p"
    done
}

apt_install() {
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        -o DPkg::Lock::Timeout=300 "$@" >>"$DIR/log/apt.log" 2>&1
}

install_packages() {
    local missing t0 policy=/usr/sbin/policy-rc.d added_policy=0
    mapfile -t missing < <(missing_packages)
    [ "${#missing[@]}" -gt 0 ] || return 0
    command -v apt-get >/dev/null ||
        die "apt-get not found: needs a Debian/Ubuntu machine with apt (missing: ${missing[*]})"
    t0=$(now_ms)
    log "installing ${missing[*]} (apt, log: $DIR/log/apt.log)"
    # The packages' postinst would start their system services (slurmctld fails without a config and so fails the
    # install); ours are private, so forbid service starts for the duration, unless a policy is there already.
    if [ ! -e "$policy" ]; then
        printf '#!/bin/sh\nexit 101\n' >"$policy"
        chmod +x "$policy"
        trap 'rm -f /usr/sbin/policy-rc.d' EXIT # also when the install fails
        added_policy=1
    fi
    # apt-get update only when needed: a fresh machine may have no package lists, a warm one has them
    if ! apt_install "${missing[@]}"; then
        log "apt-get install failed; running apt-get update and trying again"
        DEBIAN_FRONTEND=noninteractive apt-get update -q -o DPkg::Lock::Timeout=300 >>"$DIR/log/apt.log" 2>&1 ||
            { tail -n 20 "$DIR/log/apt.log" >&2; die "apt-get update failed"; }
        apt_install "${missing[@]}" || { tail -n 20 "$DIR/log/apt.log" >&2; die "apt-get install failed"; }
    fi
    if [ "$added_policy" = 1 ]; then
        rm -f "$policy"
        trap - EXIT
    fi
    log "installed in $(secs_since "$t0") s"
}

# ---------------------------------------------------------------------------------------------------- config

make_dirs() {
    mkdir -p "$DIR"
    chmod 755 "$DIR"
    mkdir -p "$DIR"/{etc,run,log,ctld,slurmd,munge,mysql}
    chmod 700 "$DIR/etc" "$DIR/mysql"
    # munged wants its socket directory searchable by all (clients) and writable by root only
    chmod 755 "$DIR/munge"
}

node_name() { hostname -s; }

# RealMemory above what slurmd detects would drain the node: leave 5 % and at least 512 MB.
real_memory_mb() {
    awk '/^MemTotal:/ { m = int($2 / 1024); margin = int(m * 0.05); if (margin < 512) margin = 512;
        print m - margin }' /proc/meminfo
}

# Writes $2 to $1 only if it differs (keeps mtimes stable); returns 0 if it changed.
write_if_changed() {
    local target=$1 content=$2
    if [ -f "$target" ] && [ "$(cat "$target")" = "$content" ]; then return 1; fi
    printf '%s\n' "$content" >"$target"
    return 0
}

db_password() {
    local f=$DIR/etc/db.pass
    [ -s "$f" ] || (umask 077 && head -c 18 /dev/urandom | base64 | tr -dc 'A-Za-z0-9' >"$f")
    cat "$f"
}

slurm_conf() {
    local node cpus mem
    node=$(node_name)
    cpus=$(nproc)
    mem=$(real_memory_mb)
    cat <<EOF
$MARK start; a copy is in $DIR/etc. One node, for tests.
ClusterName=$CLUSTER
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# cred_expire also delays a requeued job's restart (cred_expire + 1 s; Slurm's default is 120 s)
AuthInfo=socket=$DIR/munge/munge.socket,cred_expire=10
StateSaveLocation=$DIR/ctld
SlurmdSpoolDir=$DIR/slurmd
SlurmctldPidFile=$(pidfile slurmctld)
SlurmdPidFile=$(pidfile slurmd)
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# no systemd and no cgroup delegation in a container: track processes by parent pid, bind nothing
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=10
MpiDefault=none
SwitchType=switch/none
# sacct (submitit polls job states with it) needs accounting storage: slurmdbd on MariaDB
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
AccountingStoragePort=6819
# for slurmdbd connections the munge socket comes from here, not from AuthInfo
AccountingStoragePass=$DIR/munge/munge.socket
JobCompType=jobcomp/none
MailProg=/bin/true
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=$((mem / cpus))
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0,sched_interval=2,bf_interval=5
JobRequeue=1
ReturnToService=2
# short timeouts, so tests see state changes quickly
MinJobAge=5
KillWait=2
Waittime=0
InactiveLimit=0
MessageTimeout=10
SlurmctldTimeout=30
SlurmdTimeout=30
UnkillableStepTimeout=30
NodeName=$node NodeHostname=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=$PARTITION Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

slurmdbd_conf() {
    cat <<EOF
$MARK start; a copy is in $DIR/etc.
DbdHost=localhost
DbdAddr=127.0.0.1
DbdPort=6819
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$DIR/munge/munge.socket
PidFile=$(pidfile slurmdbd)
LogFile=$DIR/log/slurmdbd.log
DebugLevel=info
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort=$DB_PORT
StorageUser=slurm
StoragePass=$(db_password)
StorageLoc=slurm_acct_db
EOF
}

# /etc/slurm holds one cluster's config: refuse to replace that of a cluster still running from another directory.
check_other_cluster() {
    local other
    other=$(grep -qsF "$MARK" "$ETC_SLURM/slurm.conf" &&
        sed -n 's|^StateSaveLocation=\(.*\)/ctld$|\1|p' "$ETC_SLURM/slurm.conf") || return 0
    [ -n "$other" ] && [ "$other" != "$DIR" ] || return 0
    if DIR=$other any_running; then
        die "a local Slurm from $other is running; stop it first: MINDMAP_SLURM_DIR=$other $0 stop"
    fi
}

# Writes both configs (state-dir copy, then /etc/slurm); sets CONFIG_CHANGED=1 if either changed.
# (A global, not a status: `set -e` does not apply inside a function called as a condition.)
CONFIG_CHANGED=0
write_configs() {
    local f
    mkdir -p "$ETC_SLURM"
    for f in slurm.conf slurmdbd.conf; do
        # someone else's config is kept aside once, not silently lost
        if [ -f "$ETC_SLURM/$f" ] && ! grep -qF "$MARK" "$ETC_SLURM/$f"; then
            mv "$ETC_SLURM/$f" "$ETC_SLURM/$f.before-local-slurm"
            log "kept the existing $ETC_SLURM/$f as $f.before-local-slurm"
        fi
    done
    local dbd slurm
    dbd=$(slurmdbd_conf)
    slurm=$(slurm_conf)
    if (umask 077 && write_if_changed "$DIR/etc/slurmdbd.conf" "$dbd"); then CONFIG_CHANGED=1; fi
    if write_if_changed "$DIR/etc/slurm.conf" "$slurm"; then CONFIG_CHANGED=1; fi
    if ! cmp -s "$DIR/etc/slurm.conf" "$ETC_SLURM/slurm.conf"; then
        install -m 644 "$DIR/etc/slurm.conf" "$ETC_SLURM/"
        CONFIG_CHANGED=1
    fi
    if ! cmp -s "$DIR/etc/slurmdbd.conf" "$ETC_SLURM/slurmdbd.conf"; then
        install -m 600 "$DIR/etc/slurmdbd.conf" "$ETC_SLURM/"
        CONFIG_CHANGED=1
    fi
    chmod 600 "$ETC_SLURM/slurmdbd.conf" "$DIR/etc/slurmdbd.conf" # slurmdbd refuses a readable one
}

# ---------------------------------------------------------------------------------------------------- daemons

start_munged() {
    running munged && return 0
    local key=$DIR/munge/munge.key
    if [ ! -s "$key" ]; then
        (umask 077 && mungekey --create --keyfile="$key" 2>/dev/null) ||
            (umask 077 && head -c 1024 /dev/urandom >"$key")
    fi
    chmod 600 "$key"
    munged --key-file="$key" --socket="$DIR/munge/munge.socket" --pid-file="$(pidfile munged)" \
        --log-file="$DIR/log/munged.log" --seed-file="$DIR/munge/munged.seed" \
        </dev/null >>"$DIR/log/munged.out" 2>&1 9>&- || { cat "$DIR/log/munged.out" >&2; die "munged did not start"; }
    wait_for munged 15 "$DIR/log/munged.log" munge_works
}
munge_works() { munge -n -S "$DIR/munge/munge.socket" | unmunge -S "$DIR/munge/munge.socket"; }

# shellcheck disable=SC2120 # wait_for passes it arguments
sql() { mariadb --no-defaults -S "$DIR/run/mariadb.sock" -u root -N -B "$@"; }

start_mariadb() {
    running mariadbd && return 0
    if [ ! -d "$DIR/mysql/mysql" ]; then
        rm -rf "$DIR/mysql" && mkdir -m 700 "$DIR/mysql"
        # root logs in over the socket as the OS user root (unix_socket auth): no root password to keep
        mariadb-install-db --no-defaults --user=root --datadir="$DIR/mysql" --skip-test-db \
            --skip-name-resolve --auth-root-authentication-method=socket >>"$DIR/log/mariadb-install.log" 2>&1 ||
            { tail -n 20 "$DIR/log/mariadb-install.log" >&2; die "mariadb-install-db failed"; }
    fi
    # mariadbd does not daemonize itself: detach it from this shell and its pipes
    setsid mariadbd --no-defaults --user=root --datadir="$DIR/mysql" --socket="$DIR/run/mariadb.sock" \
        --pid-file="$(pidfile mariadbd)" --log-error="$DIR/log/mariadb.log" --port="$DB_PORT" \
        --bind-address=127.0.0.1 --skip-name-resolve --innodb-buffer-pool-size=1024M \
        --innodb-log-file-size=64M --innodb-lock-wait-timeout=900 --max-allowed-packet=16M \
        </dev/null >>"$DIR/log/mariadb.out" 2>&1 9>&- &
    wait_for mariadb 60 "$DIR/log/mariadb.log" sql -e 'select 1'
    wait_for "mariadb pid file" 10 "$DIR/log/mariadb.log" running mariadbd
    chmod 644 "$(pidfile mariadbd)" # mariadbd writes it 660; `status` works for everyone
}

# The accounting database's user; re-applied every start (cheap, and it follows a changed password file).
setup_db() {
    local pass
    pass=$(db_password)
    # shellcheck disable=SC2119 # the SQL comes on stdin
    sql <<EOF
CREATE DATABASE IF NOT EXISTS slurm_acct_db;
CREATE USER IF NOT EXISTS 'slurm'@'127.0.0.1' IDENTIFIED BY '$pass';
CREATE USER IF NOT EXISTS 'slurm'@'localhost' IDENTIFIED BY '$pass';
ALTER USER 'slurm'@'127.0.0.1' IDENTIFIED BY '$pass';
ALTER USER 'slurm'@'localhost' IDENTIFIED BY '$pass';
GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';
GRANT ALL ON slurm_acct_db.* TO 'slurm'@'localhost';
EOF
}

start_slurm_daemon() {
    local name=$1 wait_s=$2
    shift 2
    running "$name" && return 0
    rm -f "$(pidfile "$name")"
    # the daemons fork into the background themselves; their early errors go to stderr
    "$name" "$@" </dev/null >>"$DIR/log/$name.out" 2>&1 9>&- ||
        { tail -n 20 "$DIR/log/$name.out" "$DIR/log/$name.log" >&2 2>/dev/null; die "$name did not start"; }
    wait_for "$name" "$wait_s" "$DIR/log/$name.log" running "$name"
}

cluster_registered() { sacctmgr -n -P list cluster format=cluster 2>/dev/null | grep -qx "$CLUSTER"; }

register_cluster() {
    # slurmdbd creates its tables on its first start: wait until it answers
    wait_for slurmdbd 90 "$DIR/log/slurmdbd.log" sacctmgr -n list cluster
    cluster_registered || sacctmgr -i add cluster "$CLUSTER" >/dev/null ||
        die "sacctmgr add cluster $CLUSTER failed"
}

node_state() { sinfo -h -N -n "$(node_name)" -o %T 2>/dev/null; }
node_idle() { [[ "$(node_state)" =~ ^(idle|mixed|allocated)$ ]]; }

# A node left drained by an earlier run (e.g. killed daemons) is resumed once: this cluster is for tests.
resume_node_if_drained() {
    if [[ "$(node_state)" == *drain* ]]; then
        scontrol update nodename="$(node_name)" state=resume 2>/dev/null || true
    fi
}

start_all() {
    start_munged
    start_mariadb
    setup_db
    start_slurm_daemon slurmdbd 30
    register_cluster
    start_slurm_daemon slurmctld 30
    wait_for "slurmctld answering" 30 "$DIR/log/slurmctld.log" scontrol ping
    start_slurm_daemon slurmd 30
    wait_for "node registered" 30 "$DIR/log/slurmd.log" sinfo -h -n "$(node_name)"
    resume_node_if_drained
    wait_for "node $(node_name) idle" 60 "$DIR/log/slurmctld.log" node_idle
    wait_for "sacct" 30 "$DIR/log/slurmdbd.log" sacct -n -X
}

# SIGTERM to all the named daemons at once, then waits: slurmctld saves its state, mariadb flushes. Each takes
# 1-2 s; one still there after 15 s is killed.
stop_daemons() {
    local name pid pids=()
    for name in "$@"; do
        if pid=$(daemon_pid "$name"); then
            kill -TERM "$pid" 2>/dev/null || true
            pids+=("$pid")
        fi
    done
    for pid in "${pids[@]}"; do
        for _ in $(seq 150); do
            pid_alive "$pid" || break
            sleep 0.1
        done
        if pid_alive "$pid"; then
            log "$(cat "/proc/$pid/comm" 2>/dev/null) ($pid) ignored SIGTERM for 15 s; killing it"
            kill -KILL "$pid" 2>/dev/null || true
            sleep 0.5
        fi
    done
    for name in "$@"; do rm -f "$(pidfile "$name")"; done
}

# Jobs outlive slurmd (their slurmstepd keeps running): cancel them while slurmctld can still do it.
cancel_jobs() {
    running slurmctld || return 0
    local jobs
    jobs=$(squeue -h -o %A 2>/dev/null | tr '\n' ' ') || return 0
    [ -n "${jobs// /}" ] || return 0
    # shellcheck disable=SC2086 # one word per job id
    scancel $jobs 2>/dev/null || true
    for _ in $(seq 75); do
        [ -z "$(squeue -h -t running,completing,suspended -o %A 2>/dev/null)" ] && break
        sleep 0.2
    done
}

# In groups, so that slurmctld can still send its last records to slurmdbd, and slurmdbd to MariaDB.
stop_all() {
    cancel_jobs
    stop_daemons slurmd slurmctld
    stop_daemons slurmdbd
    stop_daemons mariadbd munged
}

any_running() {
    local d
    for d in "${DAEMONS[@]}"; do running "$d" && return 0; done
    return 1
}

# ---------------------------------------------------------------------------------------------------- commands

cmd_start() {
    need_root
    local t0
    t0=$(now_ms)
    make_dirs
    # one start or stop at a time (tests may start the cluster from several processes); the daemons are started
    # with fd 9 closed, else they would hold the lock for ever
    exec 9>"$DIR/.lock"
    flock -w 300 9 || die "another local_slurm.sh holds $DIR/.lock"
    install_packages
    check_other_cluster
    write_configs
    if [ "$CONFIG_CHANGED" = 1 ] && any_running; then
        log "config changed: restarting the daemons"
        stop_all
    fi
    start_all
    echo "local Slurm up in $(secs_since "$t0") s: cluster $CLUSTER, node $(node_name)" \
        "($(nproc) CPUs, $(real_memory_mb) MB), partition $PARTITION, state in $DIR"
}

cmd_stop() {
    need_root
    local t0
    t0=$(now_ms)
    [ -d "$DIR" ] || { echo "local Slurm not running (no $DIR)"; return 0; }
    exec 9>"$DIR/.lock"
    flock -w 300 9 || die "another local_slurm.sh holds $DIR/.lock"
    command -v squeue >/dev/null || { echo "local Slurm not installed"; return 0; }
    stop_all
    echo "local Slurm stopped in $(secs_since "$t0") s"
}

cmd_status() {
    local d pid up=0
    for d in "${DAEMONS[@]}"; do
        if pid=$(daemon_pid "$d"); then
            echo "$d: running (pid $pid)"
        else
            echo "$d: not running"
            up=3
        fi
    done
    if command -v sinfo >/dev/null && running slurmctld; then
        sinfo || up=3
        node_idle || up=3
    fi
    return $up
}

case "${1:-}" in
    start) cmd_start ;;
    stop) cmd_stop ;;
    status) cmd_status ;;
    *)
        echo "usage: $0 start|stop|status   (state in ${DIR})" >&2
        exit 2
        ;;
esac
