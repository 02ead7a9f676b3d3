#!/usr/bin/env bash
# A real single-node Slurm cluster on this machine for the Slurm executor's tests
# (tests/slurm.rs): munged, slurmctld and slurmd, configured by tests/slurm/slurm.conf with
# this host as controller and only node (CPUs = nproc), no accounting database.
#
# - Installs Debian's slurm-wlm and munge when missing (as root, or with password-less sudo;
#   otherwise it stops and prints the one command to run; SHEARLAB_INSTALL=never only checks).
# - Creates /etc/munge/munge.key if missing, starts munged as user munge.
# - Renders the configuration into /etc/slurm/slurm.conf (replaced only when it changed; a
#   running slurmctld/slurmd is then restarted), creates the spool, state and log folders.
# - Starts slurmctld and slurmd when they are not running, and waits until `sinfo` shows the
#   node idle (or mixed/allocated: a node with jobs is up too).
# Idempotent: on a machine where the cluster is up it only checks, in well under a second.
# SHEARLAB_SLURM_TESTS=0 skips it (the Slurm tests then skip loudly).
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'slurm-up: %s\n' "$*" >&2; }

if [ "${SHEARLAB_SLURM_TESTS:-1}" = 0 ]; then
    say "SHEARLAB_SLURM_TESTS=0: not starting Slurm (the Slurm executor's tests will skip)"
    exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
    root=self
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    root=sudo
else
    root=none
fi
as_root() {
    case "$root" in
        self) "$@" ;;
        sudo) sudo "$@" ;;
        *)
            say "this needs root: run .ci/slurm-up.sh as root (or: sudo bash .ci/slurm-up.sh)"
            exit 1
            ;;
    esac
}

packages=()
command -v slurmctld >/dev/null 2>&1 || [ -x /usr/sbin/slurmctld ] || packages+=(slurm-wlm)
[ -x /usr/sbin/munged ] || packages+=(munge)
if [ ${#packages[@]} -gt 0 ]; then
    cmd="apt-get install -y ${packages[*]}"
    if [ "${SHEARLAB_INSTALL:-auto}" = never ] || [ "$root" = none ]; then
        say "missing: ${packages[*]}. Run: sudo $cmd   (then make test again)"
        exit 1
    fi
    say "installing ${packages[*]} (Debian packages)"
    export DEBIAN_FRONTEND=noninteractive
    as_root apt-get update -qq
    as_root apt-get install -y -qq "${packages[@]}" >/dev/null
fi

running() { pgrep -x "$1" >/dev/null 2>&1; }

# munge: the key, its folders, the daemon as user munge.
if [ ! -s /etc/munge/munge.key ]; then
    say "creating /etc/munge/munge.key"
    as_root mkdir -p /etc/munge
    as_root dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
as_root mkdir -p /run/munge /var/lib/munge /var/log/munge
as_root chown munge:munge /etc/munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge
as_root chmod 0700 /etc/munge /var/lib/munge /var/log/munge
as_root chmod 0755 /run/munge
as_root chmod 0400 /etc/munge/munge.key
if ! running munged; then
    say "starting munged"
    as_root runuser -u munge -- /usr/sbin/munged
fi
for _ in $(seq 50); do
    munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break
    sleep 0.1
done
munge -n | unmunge >/dev/null || { say "munge does not work (see /var/log/munge/munged.log)"; exit 1; }

# The configuration: this host, its cores.
host=$(hostname -s)
cpus=$(nproc)
rendered=$(mktemp)
trap 'rm -f "$rendered"' EXIT
sed -e "s/@HOST@/$host/g" -e "s/@CPUS@/$cpus/g" tests/slurm/slurm.conf >"$rendered"
changed=0
if ! cmp -s "$rendered" /etc/slurm/slurm.conf; then
    say "writing /etc/slurm/slurm.conf (node $host, $cpus CPUs)"
    as_root mkdir -p /etc/slurm
    as_root install -m 0644 "$rendered" /etc/slurm/slurm.conf
    changed=1
fi
as_root mkdir -p /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/slurm
as_root chown slurm:slurm /var/spool/slurmctld /var/log/slurm /run/slurm

if [ "$changed" = 1 ]; then
    for d in slurmctld slurmd; do
        if running "$d"; then
            say "restarting $d for the new configuration"
            pid=$(cat "/run/slurm/$d.pid" 2>/dev/null || true)
            [ -n "$pid" ] && as_root kill "$pid" || true
            for _ in $(seq 50); do running "$d" || break; sleep 0.1; done
        fi
    done
fi
if ! running slurmctld; then
    say "starting slurmctld"
    as_root /usr/sbin/slurmctld
fi
if ! running slurmd; then
    say "starting slurmd"
    as_root /usr/sbin/slurmd
fi

# Wait for the node to be usable; a node left down or drained by an earlier run is resumed.
state=""
for i in $(seq 120); do
    state=$(sinfo -h -n "$host" -o '%T' 2>/dev/null | head -1 || true)
    case "$state" in
        idle | mixed | allocated | completing) break ;;
        down* | drain* | drained*)
            [ $((i % 10)) = 1 ] && as_root scontrol update nodename="$host" state=resume 2>/dev/null || true
            ;;
    esac
    sleep 0.5
done
case "$state" in
    idle | mixed | allocated | completing) say "Slurm is up: node $host $state" ;;
    *)
        say "the node did not come up (sinfo says '${state:-nothing}'); see /var/log/slurm/"
        exit 1
        ;;
esac
